"""The in-process evaluation (docs/evaluation.md, thesis §IV): trials of the planner's `TrialCore`
against the simulated person, with the thesis's metrics and 95% intervals.

Pure apart from the optional clearance map (computed by the arm package, cached on disk):
no bus. The same scenarios (goals, person seed) are used for every configuration, so the
configurations are compared on paired trials.

Per trial:
- placement error: the distance (cm) from the final goal to the centre of the placed cell;
- success: the error is within the grid's ADE (8.89 cm on the thesis's grid);
- steps: the planner steps until the place (inclusive);
- time: steps x step period plus the arm's motion time for every hover and place.
A trial is stepped as the planner process steps it (`processes/planner/reach.py`): given the
cells the arm reaches, the robot offers the nearest reachable cell when the belief holds the
goal out of reach, and a yes places there (a failure by the metric above unless that cell is
within the ADE of the goal, counted apart as `nearest`); a trial that has not placed after
`max_steps` ends there (the robot takes the object home): it counts as a failure, with its
error measured to the belief's argmax and its steps and time as spent.

With `session` N > 1 every trial of a row is a session of N consecutive trials with the same
person: the planner's profile of that person (`processes/planner/profile.py`) starts neutral
and is learned after each trial, as the planner process does between trials of one person
id; the rows are then per trial index within the session, so adaptation shows.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from placemate.drivers.sim.person import PersonParams, SimulatedPerson
from placemate.drivers.sim.scenario import make_scenario
from placemate.processes.planner.model import ModelConfig, Observation, PlacementModel
from placemate.processes.planner.profile import PersonProfile
from placemate.processes.planner.reach import UNREACHABLE_MIN, Limits, Reach
from placemate.processes.planner.session import action_message
from placemate.processes.planner.solver import SolverConfig
from placemate.processes.planner.trial import TrialCore
from placemate.runtime.config import SceneConfig, TableConfig
from placemate.runtime.grid import XY, Cell, Grid
from placemate.runtime.messages import CONFIGS, TASKS, Action, Scenario

XYZ = tuple[float, float, float]
MotionTime = Callable[[str, XYZ, XYZ], float]
GOAL_CHOICES = ("reachable", "all", "unreachable")
Z95 = 1.959963984540054

# The fallback arm model, used only when the arm package (drivers.arm) is not there: the
# held object at home is Baxter's left hand in its neutral pose, (0.634, 0.829, 0.219) in the
# base frame, with the base at (-0.25, 0.94, -0.10) in the table frame (docs/arm.md); it hovers
# 0.15 m over the table; it moves at a constant Cartesian speed plus a settle time per move,
# and a place adds the descent, release and lift.
FALLBACK_HOME: XYZ = (0.384, 1.769, 0.119)
FALLBACK_HOVER_Z = 0.15
FALLBACK_SPEED = 0.25  # m/s
FALLBACK_SETTLE = 0.3  # s
FALLBACK_PLACE_EXTRA = 2.0  # s

# The thesis's simulation results (tables IV and V): (mean, ± half-width) per metric.
THESIS: dict[tuple[str, str], dict[str, tuple[float, float]]] = {
    ("simple", "G"): {"success": (80.0, 19.20), "error_cm": (7.51, 4.19),
                      "time_s": (39.60, 7.02), "steps": (32.50, 5.14)},
    ("simple", "GY"): {"success": (100.0, 0.0), "error_cm": (3.13, 0.0),
                       "time_s": (7.75, 1.02), "steps": (8.60, 0.65)},
    ("simple", "GYR"): {"success": (100.0, 0.0), "error_cm": (3.13, 0.0),
                        "time_s": (6.05, 0.72), "steps": (7.35, 0.49)},
    ("complex", "G"): {"success": (61.82, 13.25), "error_cm": (17.77, 5.78),
                       "time_s": (105.47, 17.39), "steps": (72.16, 5.67)},
    ("complex", "GY"): {"success": (82.00, 11.03), "error_cm": (17.60, 9.39),
                        "time_s": (24.86, 2.71), "steps": (23.96, 2.18)},
    ("complex", "GYR"): {"success": (46.00, 14.31), "error_cm": (53.90, 13.45),
                         "time_s": (14.90, 2.15), "steps": (16.04, 1.92)},
}


@dataclass(frozen=True)
class Interval:
    """A mean with its 95% interval."""

    mean: float
    low: float
    high: float

    def to_json(self) -> dict[str, float | None]:
        """NaN (no values to average) becomes null."""
        return {k: (v if math.isfinite(v) else None)
                for k, v in (("mean", self.mean), ("low", self.low), ("high", self.high))}


def wilson(successes: int, n: int, z: float = Z95) -> Interval:
    """The Wilson score interval of a proportion (fractions 0..1)."""
    if n < 1:
        raise ValueError("wilson: needs at least one trial")
    if not 0 <= successes <= n:
        raise ValueError(f"wilson: successes must be within [0, {n}], got {successes}")
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    low = 0.0 if successes == 0 else max(0.0, centre - half)  # exact at the ends
    high = 1.0 if successes == n else min(1.0, centre + half)
    return Interval(p, low, high)


def t_interval(values: Sequence[float], floor: float | None = None) -> Interval:
    """The mean with Student's t 95% interval (a single value: the value itself), its low
    end clipped at `floor` for quantities that cannot go below it. NaN values (a trial on
    the bus that never placed has no error) are left out; with none left, all is NaN."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if len(x) < 1:
        return Interval(math.nan, math.nan, math.nan)
    mean = float(x.mean())
    if len(x) < 2:
        return Interval(mean, mean, mean)
    from scipy.stats import t  # scipy is slow to import; only the summary needs it

    half = float(t.ppf(0.975, len(x) - 1)) * float(x.std(ddof=1)) / math.sqrt(len(x))
    low = mean - half if floor is None else max(floor, mean - half)
    return Interval(mean, low, mean + half)


@dataclass(frozen=True)
class TrialResult:
    config: str
    task: str
    trial: int
    placed: bool  # False: ended at max_steps without a place
    success: bool
    error_cm: float
    time_s: float
    steps: int
    goal_xy: tuple[float, float]
    placed_xy: tuple[float, float]
    index: int = 0  # the trial's place within its session (0: the first, or no session)
    # How it ended: "goal", "nearest_reachable" (a yes to the offer) or "max_steps"
    reason: str = "goal"
    reachable: bool = True  # the arm reaches the final goal's cell (or no mask is given)
    nearest: bool = False  # an unreachable goal, placed at the reachable cell nearest to it

    def to_json(self) -> dict[str, Any]:
        """NaN (no error or placed point: a trial on the bus that never placed) becomes null."""
        def num(v: float) -> float | None:
            return v if math.isfinite(v) else None

        return {
            "trial": self.trial,
            "session_trial": self.index + 1,
            "placed": self.placed,
            "success": self.success,
            "error_cm": num(self.error_cm),
            "time_s": num(self.time_s),
            "steps": self.steps,
            "goal_xy": list(self.goal_xy),
            "placed_xy": [num(v) for v in self.placed_xy],
            "reason": self.reason,
            "reachable": self.reachable,
            "nearest": self.nearest,
        }


@dataclass(frozen=True)
class RowSummary:
    """One configuration and task: the thesis's table row."""

    config: str
    task: str
    trials: int
    success: Interval
    error_cm: Interval
    time_s: Interval
    steps: Interval
    unplaced: int
    wall_s: float
    index: int | None = None  # the trial index within the session, for a session's rows
    unreachable: int = 0  # trials whose goal the arm cannot reach
    nearest: int = 0  # of those, placed at the reachable cell nearest to the goal

    def to_json(self) -> dict[str, Any]:
        return {
            "config": self.config,
            "task": self.task,
            "session_trial": None if self.index is None else self.index + 1,
            "trials": self.trials,
            "success": self.success.to_json(),
            "error_cm": self.error_cm.to_json(),
            "time_s": self.time_s.to_json(),
            "steps": self.steps.to_json(),
            "unplaced": self.unplaced,
            "unreachable": self.unreachable,
            "nearest": self.nearest,
            "wall_s": self.wall_s,
        }


def summarize(results: Sequence[TrialResult], wall_s: float = 0.0,
              index: int | None = None) -> RowSummary:
    if not results:
        raise ValueError("summarize: no trials")
    first = results[0]
    return RowSummary(
        index=index,
        config=first.config,
        task=first.task,
        trials=len(results),
        success=wilson(sum(r.success for r in results), len(results)),
        error_cm=t_interval([r.error_cm for r in results], floor=0.0),
        time_s=t_interval([r.time_s for r in results], floor=0.0),
        steps=t_interval([float(r.steps) for r in results], floor=0.0),
        unplaced=sum(not r.placed for r in results),
        wall_s=wall_s,
        unreachable=sum(not r.reachable for r in results),
        nearest=sum(r.nearest for r in results),
    )


def constant_motion_time(kind: str, start: XYZ, target: XYZ) -> float:
    """The fallback motion model: straight-line distance at a constant speed, plus settling,
    plus the descent, release and lift of a place."""
    extra = FALLBACK_PLACE_EXTRA if kind == "place" else 0.0
    return math.dist(start, target) / FALLBACK_SPEED + FALLBACK_SETTLE + extra


@dataclass(frozen=True)
class ArmModel:
    """What the time until completion needs of the arm: its motion-time model, where the held
    object starts, and the height of the held object's point over a hovered cell."""

    motion_time: MotionTime = constant_motion_time
    home: XYZ = FALLBACK_HOME
    hover_z: float = FALLBACK_HOVER_Z
    name: str = "constant (evaluation fallback)"


def arm_model() -> ArmModel:
    """The arm package's motion model and geometry if it is there, else the fallback."""
    try:
        from placemate.drivers.arm.kinematics import ArmGeometry
        from placemate.drivers.arm.motion import motion_time
    except ImportError:
        return ArmModel()
    geometry = ArmGeometry()
    return ArmModel(motion_time, geometry.home_point, geometry.hover_point((0.0, 0.0))[2],
                    "placemate.drivers.arm.motion")


def reachable_cells(
    table: TableConfig, scene: SceneConfig, cache_dir: Path | None
) -> tuple[np.ndarray | None, str]:
    """The clearance map of the holding arm if the arm package provides it (None and the
    reason otherwise)."""
    try:
        from placemate.drivers.arm.clearance import clearance_map
    except ImportError:
        return None, "all cells (drivers.arm.clearance is not available)"
    valid = np.asarray(clearance_map(table, scene, cache_dir), dtype=bool)
    if valid.shape != tuple(table.grid):
        raise ValueError(f"clearance map: shape {valid.shape} does not match the grid {table.grid}")
    if valid.sum() < 2:
        raise ValueError("clearance map: fewer than two reachable cells; check the scene")
    return valid, f"{int(valid.sum())} of {valid.size} cells reachable (clearance map)"


def unreachable_goals(
    table: TableConfig, scene: SceneConfig, cache_dir: Path | None
) -> tuple[np.ndarray, np.ndarray, str]:
    """Goals only where the holding arm cannot reach, to measure the robot's offer of the
    nearest reachable cell: the clearance map the planner is held to, the cells the goals
    are drawn from (`Evaluator(..., valid, goal_cells=...)`) and a note. ValueError when
    there is no clearance map or the arm reaches every cell."""
    valid, note = reachable_cells(table, scene, cache_dir)
    if valid is None:
        raise ValueError(f"goals: unreachable needs the arm's clearance map; {note}")
    if valid.all():
        raise ValueError("goals: unreachable: the arm reaches every cell of this scene")
    return valid, ~valid, f"the {int((~valid).sum())} cells the arm cannot reach; planner: {note}"


@dataclass(frozen=True)
class EvalSettings:
    configs: tuple[str, ...] = ("G", "GY", "GYR")
    tasks: tuple[str, ...] = ("simple", "complex")
    profile: str = "calibrated"
    trials: int = 50
    seed: int = 0
    horizon: int = 2
    width: int = 8
    person: PersonParams = field(default_factory=PersonParams)
    step_period: float = 1.0
    max_steps: int = 150
    goal_jitter: float = 0.0  # 0: goals at cell centres; 1: anywhere in the cell
    session: int = 1  # consecutive trials with the same person (the profile kept between them)
    adapt: bool = True  # the planner learns the person (calibrated profile); False: fixed model

    def __post_init__(self) -> None:
        for c in self.configs:
            if c not in CONFIGS:
                raise ValueError(f"configs: unknown {c!r}; choose from {', '.join(CONFIGS)}")
        for t in self.tasks:
            if t not in TASKS:
                raise ValueError(f"tasks: unknown {t!r}; choose from {', '.join(TASKS)}")
        if not self.configs or not self.tasks:
            raise ValueError("configs, tasks: name at least one of each")
        if self.trials < 1:
            raise ValueError(f"trials: must be >= 1, got {self.trials}")
        if not 0 <= self.seed < 1 << 32:
            raise ValueError(f"seed: must be within [0, 2^32), got {self.seed}")
        if not (math.isfinite(self.step_period) and self.step_period > 0):
            raise ValueError(f"step_period: must be positive seconds, got {self.step_period}")
        if not 0.0 <= self.goal_jitter <= 1.0:
            raise ValueError(f"goal_jitter: a fraction of the cell in [0, 1], got {self.goal_jitter}")
        if self.max_steps < 1:
            raise ValueError(f"max_steps: must be >= 1, got {self.max_steps}")
        if not 1 <= self.session <= 100:
            raise ValueError(f"session: trials per session must be within 1..100, got {self.session}")


class Evaluator:
    """Runs trials of one scene in-process."""

    def __init__(
        self,
        settings: EvalSettings,
        table: TableConfig | None = None,
        scene: SceneConfig | None = None,
        valid: np.ndarray | None = None,
        arm: ArmModel | None = None,
        goal_cells: np.ndarray | None = None,
    ) -> None:
        self.settings = settings
        self.table = table or TableConfig()
        self.scene = scene or SceneConfig()
        self.grid = Grid(self.table.size, self.table.grid)
        self.objects: dict[str, tuple[float, float]] = {
            o.name: (float(o.xy[0]), float(o.xy[1])) for o in self.scene.objects
        }
        self.model = PlacementModel(self.grid, self.objects, ModelConfig(profile=settings.profile))
        self.valid = valid  # the cells the arm reaches (None: all), as the planner is told
        # where goals are drawn (None: the reachable cells); goals outside `valid` are
        # the robot's to say it cannot reach and offer the nearest reachable cell
        self.goal_cells = valid if goal_cells is None else goal_cells
        self.reach = None if valid is None else Reach(self.grid, valid, UNREACHABLE_MIN)
        self.arm = arm or ArmModel()

    def scenario(self, task: str, trial: int, index: int = 0) -> Scenario:
        """The scenario of trial `trial` of `task` (of its session's trial `index`): the same
        for every configuration; a session's first trial is the trial without sessions."""
        seq = [self.settings.seed, TASKS.index(task), trial] + ([index] if index else [])
        return make_scenario(task, np.random.default_rng(seq), self.goal_cells, self.grid,
                             self.settings.person, self.settings.goal_jitter)

    def run_trial(self, config: str, task: str, trial: int) -> TrialResult:
        return self.session_trial(config, task, trial, 0, PersonProfile.neutral())[0]

    def run_session(self, config: str, task: str, trial: int) -> list[TrialResult]:
        """The `session` trials of one person, the profile learned after each."""
        profile = PersonProfile.neutral("simulated")
        out = []
        for index in range(self.settings.session):
            result, profile = self.session_trial(config, task, trial, index, profile)
            out.append(result)
        return out

    def session_trial(self, config: str, task: str, trial: int, index: int,
                      profile: PersonProfile) -> tuple[TrialResult, PersonProfile]:
        """One trial with the person's `profile`; its result and the profile learned. The
        trial is stepped as the planner process steps it (`reach.Limits`): with a reachable
        mask, the offer of the nearest reachable cell; always, the step limit. The person
        hears what the robot would publish (`session.action_message`)."""
        s = self.settings
        scenario = self.scenario(task, trial, index)
        person = SimulatedPerson(scenario, self.objects, self.grid, s.person)
        # Seeded as the planner process seeds it: its seed plus the trial number.
        solver = SolverConfig(horizon=s.horizon, width=s.width,
                              seed=s.seed + trial + index * s.trials)
        core = TrialCore(self.model, solver, config, self.valid, profile=profile, adapt=s.adapt)
        limits = Limits(core, self.reach, s.max_steps)
        arm_xyz = self.arm.home
        elapsed = 0.0
        action: Action | None = None
        while not core.done and not limits.at_limit:
            step = core.step_index
            act = person.act(step, action, core.held_xy)
            decision = limits.step(Observation(pointing=act.pointing, answer=act.answer,
                                               refs=act.refs))
            action = action_message(trial, step, self.grid, decision, self.scene.held, limits.offer)
            elapsed += s.step_period
            if decision.kind in ("hover", "place") and decision.cell is not None:
                # A place goes down from the hover point and back up to it.
                over = (*self.grid.center(decision.cell), self.arm.hover_z)
                elapsed += self.arm.motion_time(decision.kind, arm_xyz, over)
                arm_xyz = over
        placed = action is not None and action.kind == "place" and action.cell is not None
        if placed and action is not None and action.cell is not None:
            cell = action.cell
            reason = "nearest_reachable" if limits.offer is not None else "goal"
        else:
            cell = self.grid.cell(int(np.argmax(core.belief)))
            reason = "max_steps"
        placed_xy = self.grid.center(cell)
        goal = person.final_goal()
        error = math.dist(goal, placed_xy)
        return TrialResult(
            config=config,
            task=task,
            trial=trial,
            placed=placed,
            success=placed and error <= self.grid.ade + 1e-12,
            error_cm=100.0 * error,
            time_s=elapsed,
            steps=core.step_index,
            goal_xy=goal,
            placed_xy=placed_xy,
            index=index,
            reason=reason,
            reachable=self.nearest_cell(goal) is None,
            nearest=placed and self.nearest_cell(goal) == cell,
        ), core.learned()

    def nearest_cell(self, goal: XY) -> Cell | None:
        """The reachable cell nearest to an unreachable goal's cell, where the robot should
        offer to place; None for a goal the arm reaches (or with no reachable mask)."""
        cell = self.grid.cell_of(goal)
        if self.valid is None or self.valid[cell]:
            return None
        return self.grid.nearest_valid(self.valid, cell)

    def run(
        self, progress: Callable[[int, int, str], None] | None = None
    ) -> tuple[list[RowSummary], list[TrialResult]]:
        """Every configuration x task; `progress(done, total, label)` after each trial."""
        s = self.settings
        total = len(s.configs) * len(s.tasks) * s.trials
        rows: list[RowSummary] = []
        results: list[TrialResult] = []
        done = 0
        for task in s.tasks:
            for config in s.configs:
                start = time.perf_counter()
                row: list[TrialResult] = []
                for trial in range(s.trials):
                    row.extend(self.run_session(config, task, trial))
                    done += 1
                    if progress is not None:
                        progress(done, total, f"{config} {task}")
                wall = time.perf_counter() - start
                if s.session == 1:
                    rows.append(summarize(row, wall))
                else:
                    rows.extend(summarize([r for r in row if r.index == i], wall / s.session, i)
                                for i in range(s.session))
                results.extend(row)
        return rows, results


def _fmt(iv: Interval, scale: float = 1.0, digits: int = 1) -> str:
    if not math.isfinite(iv.mean):
        return "n/a"
    mean, low, high = (f"{v * scale:.{digits}f}" for v in (iv.mean, iv.low, iv.high))
    return f"{mean} [{low}, {high}]"


def format_table(rows: Sequence[RowSummary], thesis: bool = False) -> str:
    """The thesis-style table: means with 95% intervals; `thesis` adds its tables IV/V."""
    sessions = any(r.index is not None for r in rows)
    trial_col = f"{'trial':<6}" if sessions else ""
    pad = " " * len(trial_col)
    header = f"{'task':<8} {'config':<7} {trial_col}{'success (%)':<20} {'error (cm)':<20} " \
             f"{'time (s)':<22} {'steps (#)':<20}"
    lines = [header, "-" * len(header)]
    for r in rows:
        unplaced = f"  ({r.unplaced} not placed)" if r.unplaced else ""
        if r.unreachable:
            unplaced += f"  ({r.nearest} of {r.unreachable} unreachable goals at the nearest cell)"
        index = pad if r.index is None else f"{r.index + 1:<6}"
        lines.append(
            f"{r.task:<8} {r.config:<7} {index}{_fmt(r.success, 100.0):<20} {_fmt(r.error_cm, 1, 2):<20} "
            f"{_fmt(r.time_s):<22} {_fmt(r.steps):<20}{unplaced}"
        )
        ref = THESIS.get((r.task, r.config))  # the thesis simulated G, GY, GYR only
        if thesis and ref is not None:
            cells = [f"{m:.2f} ± {h:.2f}" for m, h in
                     (ref[k] for k in ("success", "error_cm", "time_s", "steps"))]
            lines.append(f"{'':<8} {'thesis':<7} {pad}{cells[0]:<20} {cells[1]:<20} "
                         f"{cells[2]:<22} {cells[3]:<20}")
    return "\n".join(lines)


def results_json(
    settings: EvalSettings, rows: Sequence[RowSummary], extra: Mapping[str, Any] | None = None,
    trials: Sequence[TrialResult] = (),
) -> dict[str, Any]:
    """The `--json` document (docs/evaluation.md); with `trials`, each row lists its trials."""
    out: dict[str, Any] = {
        "profile": settings.profile,
        "horizon": settings.horizon,
        "width": settings.width,
        "person": settings.person.to_mapping(),
        "seed": settings.seed,
        "step_period": settings.step_period,
        "max_steps": settings.max_steps,
        "goal_jitter": settings.goal_jitter,
        "session": settings.session,
        "adapt": settings.adapt,
    }
    out.update(extra or {})
    out["results"] = [r.to_json() for r in rows]
    if trials:
        for row, doc in zip(rows, out["results"], strict=True):
            doc["per_trial"] = [t.to_json() for t in trials
                                if t.config == row.config and t.task == row.task
                                and (row.index is None or t.index == row.index)]
    return out
