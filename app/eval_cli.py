"""`placemate eval`: the thesis's evaluation (docs/evaluation.md) with the simulated person.

Progress on stderr, the table on stdout, `--json F` for the numbers, `--plots DIR` for the
figures (like the thesis's figures 3-5). docs/evaluation.md describes all of it.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from placemate.app.evaluation import (
    GOAL_CHOICES,
    EvalSettings,
    Evaluator,
    TrialResult,
    arm_model,
    format_table,
    reachable_cells,
    results_json,
    unreachable_goals,
)
from placemate.drivers.sim.person import PERSON_PRESETS, PersonParams
from placemate.processes.planner.model import PROFILES
from placemate.runtime.config import SceneConfig, TableConfig

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

EXIT_USAGE = 2
EXIT_RUNTIME = 1
RUNTIME_DEPLOY = "sim"


def _names(text: str) -> tuple[str, ...]:
    return tuple(p.strip() for p in text.split(",") if p.strip())


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="placemate eval",
        description="Run trials of the planner against the simulated person and print the "
        "thesis-style table (means with 95% intervals).",
    )
    p.add_argument("--configs", default="G,GY,GYR", help="comma-separated configurations")
    p.add_argument("--tasks", default="simple,complex", help="comma-separated: simple, complex")
    p.add_argument("--profile", default="calibrated", choices=PROFILES, help="likelihood profile")
    p.add_argument("--trials", type=int, default=50, help="trials per configuration and task")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the scenarios (the same for every configuration)")
    p.add_argument("--horizon", type=int, default=2, help="solver horizon H")
    p.add_argument("--width", type=int, default=8, help="sampled observations per action C")
    p.add_argument("--person", default="", metavar="K=V,...",
                   help="person parameters, optionally after a preset "
                   f"({', '.join(PERSON_PRESETS)}); keys: {', '.join(PersonParams.field_names())}")
    p.add_argument("--step-period", type=float, default=1.0, help="seconds per planner step")
    p.add_argument("--max-steps", type=int, default=150, help="a trial ends unplaced after this")
    p.add_argument("--goal-jitter", type=float, default=0.0,
                   help="goals at cell centres (0) or anywhere up to the whole cell (1)")
    p.add_argument("--session", type=int, default=1, metavar="N",
                   help="each trial is a session of N consecutive trials with the same person, "
                   "the planner keeping its profile of them; rows per trial index")
    p.add_argument("--no-adapt", action="store_true",
                   help="the planner does not learn the person (the fixed model of before)")
    p.add_argument("--goals", default="reachable", choices=GOAL_CHOICES,
                   help="goal cells: those the holding arm reaches (clearance map), all, or only those "
                        "it cannot reach (to measure its offer of the nearest reachable cell)")
    p.add_argument("--deploy", default=None, help="take the table and scene from a deploy file")
    p.add_argument("--cache-dir", default=None,
                   help="where the clearance map is cached (default: the arm package's, "
                   "$PLACEMATE_CACHE or .placemate/cache)")
    p.add_argument("--json", dest="json_path", default=None, metavar="F",
                   help="write the results as JSON")
    p.add_argument("--plots", default=None, metavar="DIR", help="write PNG figures into DIR")
    p.add_argument("--thesis", action="store_true",
                   help="print the thesis's tables IV/V beside ours")
    p.add_argument("--runtime", action="store_true",
                   help="run the trials through the multi-process system on the bus (starts "
                   f"`placemate up` on --deploy, default {RUNTIME_DEPLOY})")
    p.add_argument("--attach", action="store_true",
                   help="with --runtime: use the system already running on --deploy's bus "
                   "(its planner settings are then its own)")
    p.add_argument("--time-scale", type=float, default=1.0,
                   help="with --runtime: simulated time runs this many times faster")
    p.add_argument("--trial-timeout", type=float, default=120.0,
                   help="with --runtime: wall seconds before a trial is stopped")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="with --runtime: override a deploy-file key")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


class Progress:
    """A progress bar on stderr: redrawn in place on a terminal, every 10% otherwise."""

    def __init__(self, out: TextIO) -> None:
        self.out = out
        self.tty = out.isatty()
        self.last_tenth = -1

    def __call__(self, done: int, total: int, label: str) -> None:
        width = 30
        filled = width * done // total
        line = f"[{'#' * filled}{'.' * (width - filled)}] {done}/{total} {label}"
        if self.tty:
            self.out.write("\r" + line.ljust(70))
            if done == total:
                self.out.write("\n")
        elif 10 * done // total != self.last_tenth:
            self.last_tenth = 10 * done // total
            self.out.write(line + "\n")
        self.out.flush()


def write_plots(results: Sequence[TrialResult], directory: Path, ade_cm: float) -> list[Path]:
    """Figures like the thesis's 3-5: the error histogram, the error by configuration, the
    error against steps coloured by configuration; one panel per task."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    directory.mkdir(parents=True, exist_ok=True)
    tasks = list(dict.fromkeys(r.task for r in results))
    configs = list(dict.fromkeys(r.config for r in results))
    colours = {c: plt.get_cmap("tab10")(i % 10) for i, c in enumerate(configs)}

    def panels(title: str) -> tuple[Figure, list[Axes]]:
        fig, axes = plt.subplots(1, len(tasks), figsize=(5.5 * len(tasks), 4.2), squeeze=False)
        fig.suptitle(title)
        return fig, list(axes[0])

    def save(fig: Figure, name: str) -> Path:
        fig.tight_layout()
        path = directory / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return path

    fig, axes = panels("Placement distance error")
    for ax, task in zip(axes, tasks, strict=True):
        ax.hist([r.error_cm for r in results if r.task == task], bins=30, edgecolor="white")
        ax.axvline(ade_cm, color="tab:red", linestyle="--", label=f"ADE {ade_cm:.2f} cm")
        ax.set(title=f"{task} task", xlabel="error (cm)", ylabel="trials")
        ax.legend()
    written = [save(fig, "error_histogram.png")]

    fig, axes = panels("Placement distance error by configuration")
    for ax, task in zip(axes, tasks, strict=True):
        data = [[r.error_cm for r in results if r.task == task and r.config == c] for c in configs]
        ax.boxplot(data, tick_labels=configs)
        ax.axhline(ade_cm, color="tab:red", linestyle="--", label="ADE")
        ax.set(title=f"{task} task", xlabel="configuration", ylabel="error (cm)")
        ax.legend()
    written.append(save(fig, "error_by_config.png"))

    fig, axes = panels("Placement distance error against steps until completion")
    for ax, task in zip(axes, tasks, strict=True):
        for c in configs:
            rows = [r for r in results if r.task == task and r.config == c]
            ax.scatter([r.steps for r in rows], [r.error_cm for r in rows], color=colours[c],
                       label=c, s=18, alpha=0.75)
        ax.axhline(ade_cm, color="tab:red", linestyle="--", linewidth=1)
        ax.set(title=f"{task} task", xlabel="steps until completion", ylabel="error (cm)")
        ax.legend()
    written.append(save(fig, "error_vs_steps.png"))
    return written


@contextlib.contextmanager
def _stdout_to_stderr() -> Iterator[None]:
    """Send whatever is written to file descriptor 1 to 2 meanwhile, so that stdout holds
    only the table."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def _scene(deploy_path: str | None) -> tuple[TableConfig, SceneConfig]:
    if deploy_path is None:
        return TableConfig(), SceneConfig()
    from placemate.runtime.config import load_deploy

    deploy = load_deploy(deploy_path, [])
    return deploy.table, deploy.scene


def cli(argv: list[str]) -> int:
    a = parser().parse_args(argv)
    try:
        settings = EvalSettings(
            configs=_names(a.configs),
            tasks=_names(a.tasks),
            profile=a.profile,
            trials=a.trials,
            seed=a.seed,
            horizon=a.horizon,
            width=a.width,
            person=PersonParams.from_overrides(a.person),
            step_period=a.step_period,
            max_steps=a.max_steps,
            goal_jitter=a.goal_jitter,
            session=a.session,
            adapt=not a.no_adapt,
        )
        deploy_path = a.deploy or (RUNTIME_DEPLOY if a.runtime else None)
        table, scene = _scene(deploy_path)
        if not (math.isfinite(a.time_scale) and a.time_scale > 0):
            raise ValueError(f"--time-scale: must be positive, got {a.time_scale}")
        if a.runtime and a.no_adapt:
            raise ValueError("--no-adapt: in-process only; the running planner always adapts")
    except (ValueError, OSError) as e:  # ConfigError is a ValueError too
        print(f"placemate eval: {e}", file=sys.stderr)
        return EXIT_USAGE
    except ImportError as e:  # a deploy file naming a process this build lacks
        print(f"placemate eval: {deploy_path}: {e}", file=sys.stderr)
        return EXIT_USAGE
    cache_dir = None if a.cache_dir is None else Path(a.cache_dir)
    goal_cells = None
    if a.goals == "reachable":
        with _stdout_to_stderr():  # pybullet prints a banner on the C-level stdout
            valid, goals_note = reachable_cells(table, scene, cache_dir)
    elif a.goals == "unreachable":
        try:
            with _stdout_to_stderr():
                valid, goal_cells, goals_note = unreachable_goals(table, scene, cache_dir)
        except ValueError as e:
            print(f"placemate eval: {e}", file=sys.stderr)
            return EXIT_USAGE
    else:
        valid, goals_note = None, "all cells (--goals all)"
    arm = arm_model()
    evaluator = Evaluator(settings, table, scene, valid, arm, goal_cells)
    print(f"profile {settings.profile}, H={settings.horizon}, C={settings.width}, "
          f"{settings.trials} trials per row, seed {settings.seed}; goals: {goals_note}; "
          f"arm motion: {arm.name}", file=sys.stderr)
    progress = None if a.quiet else Progress(sys.stderr)
    extra: dict[str, object] = {"mode": "in-process", "goals": goals_note, "motion": arm.name}
    if a.runtime and deploy_path is not None:
        from placemate.app.eval_runtime import run_runtime

        log = Path(".placemate") / "eval" / f"up-{time.strftime('%Y%m%d-%H%M%S')}.log"
        try:
            rows, results = run_runtime(settings, evaluator, deploy_path, a.set, a.time_scale,
                                        a.trial_timeout, a.attach, log, progress)
        except ValueError as e:
            print(f"placemate eval: {e}", file=sys.stderr)
            return EXIT_USAGE
        except TimeoutError as e:
            print(f"placemate eval: the system did not come up: {e} (log: {log})",
                  file=sys.stderr)
            return EXIT_RUNTIME
        extra.update(mode="runtime", deploy=deploy_path, time_scale=a.time_scale,
                     motion="the deploy file's arm driver")
    else:
        rows, results = evaluator.run(progress)
    print(format_table(rows, thesis=a.thesis))
    if a.json_path is not None:
        doc = results_json(settings, rows, extra, results)
        Path(a.json_path).write_text(json.dumps(doc, indent=2) + "\n")
    if a.plots is not None:
        for path in write_plots(results, Path(a.plots), 100.0 * evaluator.grid.ade):
            print(f"wrote {path}", file=sys.stderr)
    return 0
