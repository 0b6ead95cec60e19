"""`placemate bench planner`: decision latency of the planner (belief update plus plan) over
grids, horizons and widths; and, in the same run, pomdp_py's POUCT on the same model as the
baseline, with per-decision time and success over simulated simple GY trials beside ours.

POUCT plans on the same generative model the solver samples from (goal cell state, the
transition of eq. 2, the discretised pointing, the yes/no answers, Table II rewards) with the
same preconditions (HOVER and PLACE only at the belief's argmax, PLACE only from the
profile's `place_min` on) and the same horizon; both planners' beliefs are updated by the
same exact Bayes filter after every step.
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from placemate.drivers.sim.person import PersonParams, SimulatedPerson
from placemate.drivers.sim.scenario import make_scenario
from placemate.processes.planner.model import (
    GAMMA,
    REWARD_PLACE_BAD,
    REWARD_PLACE_GOOD,
    REWARD_WAIT,
    ModelConfig,
    Observation,
    PlacementModel,
)
from placemate.processes.planner.solver import PLACE_MIN, Decision, Solver, SolverConfig
from placemate.processes.planner.trial import TrialCore
from placemate.runtime.config import DEFAULT_OBJECTS
from placemate.runtime.grid import Grid
from placemate.runtime.messages import Ref

TABLE = (1.135, 1.88)
OBJECTS = {o.name: (float(o.xy[0]), float(o.xy[1])) for o in DEFAULT_OBJECTS}
GRIDS = ((9, 15), (18, 30))
CASES = [(g, h, c) for g in GRIDS for h in (1, 2, 3) for c in (4, 8)] + [((18, 30), 3, 5)]
TARGETS_MS = {((9, 15), 2, 8): 1.0, ((9, 15), 3, 8): 10.0, ((18, 30), 3, 5): 25.0}
FIXED_CASE = ((9, 15), 2, 8)  # the adapting planner beside the fixed model
FIXED_ROUNDS = 5
DECISIONS = 300
WARMUP = 10
TRIALS = 200
MAX_STEPS = 30
HORIZON = 3
WIDTH = 8
POUCT_SIMS = 400


def _percentile(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q))


def latency(shape: tuple[int, int], horizon: int, width: int, decisions: int = DECISIONS,
            seed: int = 0, adapt: bool = True) -> list[float]:
    """Seconds per decision (update + plan, GYR, calibrated) along simulated trials, the
    planner learning the person (`adapt`) or with the fixed model."""
    grid = Grid(TABLE, shape)
    model = PlacementModel(grid, OBJECTS, ModelConfig())
    rng = np.random.default_rng(seed)
    times: list[float] = []
    trial = 0
    core = TrialCore(model, SolverConfig(horizon=horizon, width=width, seed=seed), "GYR",
                     adapt=adapt)
    goal = grid.center(grid.cell(int(rng.integers(grid.n))))
    refs = [Ref(d, name) for name in OBJECTS for d in ("left", "right", "front", "behind")]
    while len(times) < decisions + WARMUP:
        if core.done or core.step_index >= MAX_STEPS:
            trial += 1
            core = TrialCore(model, SolverConfig(horizon=horizon, width=width, seed=trial),
                             "GYR", adapt=adapt)
            goal = grid.center(grid.cell(int(rng.integers(grid.n))))
        hovered = core.hovered
        answer = None if hovered is None else grid.cell_of(goal) == hovered
        pointing = (float(goal[0] + rng.normal(0, 0.12)), float(goal[1] + rng.normal(0, 0.12)))
        said = (refs[int(rng.integers(len(refs)))],) if rng.random() < 0.5 else ()
        obs = Observation(pointing=pointing, answer=answer, refs=said)
        start = time.perf_counter()
        core.step(obs)
        times.append(time.perf_counter() - start)
    return times[WARMUP:]


Decide = Callable[[np.ndarray, "tuple[float, float] | None"], Decision]


def run_trials(make_decide: Callable[[PlacementModel, int], Decide], label: str,
               trials: int = TRIALS) -> tuple[float, list[float]]:
    """Success rate and per-decision seconds (update + plan) over simple GY trials with the
    simulated person; `make_decide(model, trial)` gives the planner of one trial."""
    grid = Grid(TABLE, (9, 15))
    model = PlacementModel(grid, OBJECTS, ModelConfig())
    params = PersonParams()
    successes = 0
    times: list[float] = []
    for trial in range(trials):
        scenario = make_scenario("simple", np.random.default_rng([7, trial]), None, grid, params)
        person = SimulatedPerson(scenario, OBJECTS, grid, params)
        decide = make_decide(model, trial)
        belief = model.uniform()
        last: Decision | None = None
        held: tuple[float, float] | None = None
        for step in range(MAX_STEPS):
            act = person.act(step, last, held)
            obs = Observation(pointing=act.pointing, answer=act.answer)  # GY: no references
            hovered = last.cell if last is not None and last.kind == "hover" else None
            start = time.perf_counter()
            belief = model.update(belief, obs, hovered, held)
            last = decide(belief, held)
            times.append(time.perf_counter() - start)
            if last.cell is not None:
                held = grid.center(last.cell)
            if last.kind == "place":
                break
        if last is not None and last.kind == "place" and last.cell is not None:
            error = math.dist(person.final_goal(), grid.center(last.cell))
            successes += error <= grid.ade + 1e-12
        if (trial + 1) % 50 == 0:
            print(f"  {label}: {trial + 1}/{trials} trials, success so far "
                  f"{successes / (trial + 1):.1%}", flush=True)
    return successes / trials, times


def ours(model: PlacementModel, trial: int) -> Decide:
    return Solver(model, SolverConfig(horizon=HORIZON, width=WIDTH, seed=trial), "GY").decide


def pouct(sims: int) -> Callable[[PlacementModel, int], Decide]:
    """Planners that use pomdp_py's POUCT on the same generative model."""
    return lambda model, trial: pouct_decider(model, sims, trial)


def pouct_decider(model: PlacementModel, sims: int, seed: int = 0) -> Decide:
    """A decide function that plans with pomdp_py's POUCT on the same generative model."""
    import pomdp_py

    grid = model.grid
    n = grid.n
    cfg = model.config
    _, gen = model.pointing_table
    yes_hit, yes_miss = model.answer_generative
    good, bad = model.hover_rewards(HORIZON)
    place_min = PLACE_MIN[cfg.profile]
    random.seed(seed)  # pomdp_py draws from Python's random module
    placed_state = n  # the terminal state: the object is down

    class GoalState(pomdp_py.State):  # type: ignore[misc]
        def __init__(self, cell: int) -> None:
            self.cell = cell

        def __hash__(self) -> int:
            return self.cell

        def __eq__(self, other: object) -> bool:
            return isinstance(other, GoalState) and other.cell == self.cell

    class Act(pomdp_py.Action):  # type: ignore[misc]
        def __init__(self, kind: str, cell: int) -> None:
            self.kind, self.cell = kind, cell

        def __hash__(self) -> int:
            return hash((self.kind, self.cell))

        def __eq__(self, other: object) -> bool:
            return isinstance(other, Act) and (other.kind, other.cell) == (self.kind, self.cell)

    class Obs(pomdp_py.Observation):  # type: ignore[misc]
        def __init__(self, pointed: int, answer: int) -> None:
            self.pointed, self.answer = pointed, answer  # -1: none; answer 0 no, 1 yes

        def __hash__(self) -> int:
            return hash((self.pointed, self.answer))

        def __eq__(self, other: object) -> bool:
            return isinstance(other, Obs) and (other.pointed, other.answer) == (
                self.pointed, self.answer)

    gen_cum = np.cumsum(gen, axis=1)

    class Transition(pomdp_py.TransitionModel):  # type: ignore[misc]
        def sample(self, state: GoalState, action: Act) -> GoalState:
            if state.cell == placed_state or action.kind == "place":
                return GoalState(placed_state)
            if random.random() < cfg.k or n == 1:
                return state
            other = random.randrange(n - 1)
            return GoalState(other if other < state.cell else other + 1)

    class Observe(pomdp_py.ObservationModel):  # type: ignore[misc]
        def sample(self, next_state: GoalState, action: Act) -> Obs:
            g = next_state.cell
            if g == placed_state:
                return Obs(-1, -1)
            pointed = -1
            if random.random() < cfg.point_rate:
                pointed = min(int(np.searchsorted(gen_cum[g], random.random())), n - 1)
            answer = -1
            if action.kind == "hover" and random.random() < cfg.answer_rate:
                p_yes = yes_hit if g == action.cell else yes_miss
                answer = int(random.random() < p_yes)
            return Obs(pointed, answer)

    class Reward(pomdp_py.RewardModel):  # type: ignore[misc]
        def sample(self, state: GoalState, action: Act, next_state: GoalState) -> float:
            if state.cell == placed_state:
                return 0.0
            if action.kind == "place":
                return REWARD_PLACE_GOOD if state.cell == action.cell else REWARD_PLACE_BAD
            if action.kind == "hover":
                return good if state.cell == action.cell else bad
            return REWARD_WAIT

    class Policy(pomdp_py.RolloutPolicy):  # type: ignore[misc]
        def __init__(self) -> None:
            self.actions: list[Act] = []

        def get_all_actions(self, state: Any = None, history: Any = None) -> list[Act]:
            return self.actions

        def rollout(self, state: Any, history: Any = None) -> Act:
            return random.choice(self.actions)

    policy = Policy()

    def decide(belief: np.ndarray, held_xy: tuple[float, float] | None) -> Decision:
        best = int(np.argmax(belief))
        policy.actions = [Act("wait", -1), Act("hover", best)]
        if belief[best] >= place_min:  # the same precondition as ours
            policy.actions.append(Act("place", best))
        hist = pomdp_py.Histogram({GoalState(i): float(p) for i, p in enumerate(belief)})
        agent = pomdp_py.Agent(hist, policy, Transition(), Observe(), Reward())
        planner = pomdp_py.POUCT(max_depth=HORIZON, discount_factor=GAMMA, num_sims=sims,
                                 exploration_const=25.0, rollout_policy=policy)
        action = planner.plan(agent)
        cell = None if action.kind == "wait" else grid.cell(action.cell)
        return Decision(action.kind, cell, float("nan"))

    return decide


def bench() -> dict[str, Any]:
    print("planner decision latency (belief update + plan, GYR, calibrated):")
    print(f"  {'grid':>6} {'H':>2} {'C':>2} {'p50 ms':>8} {'p99 ms':>8}  target")
    rows: list[dict[str, Any]] = []
    for shape, horizon, width in CASES:
        ts = latency(shape, horizon, width)
        p50, p99 = 1e3 * _percentile(ts, 50), 1e3 * _percentile(ts, 99)
        target = TARGETS_MS.get((shape, horizon, width))
        note = "" if target is None else f"p50 <= {target:g} ms: {'met' if p50 <= target else 'MISSED'}"
        print(f"  {shape[0]:>2}x{shape[1]:<3} {horizon:>2} {width:>2} {p50:>8.3f} {p99:>8.3f}  {note}",
              flush=True)
        rows.append({"grid": list(shape), "horizon": horizon, "width": width,
                     "p50_ms": round(p50, 4), "p99_ms": round(p99, 4)})
    # The cost of learning the person, beside the fixed model in the same run (alternating
    # rounds, so both see the same load).
    shape, horizon, width = FIXED_CASE
    fixed_ts: list[float] = []
    adapt_ts: list[float] = []
    for _ in range(FIXED_ROUNDS):
        fixed_ts += latency(shape, horizon, width, adapt=False)
        adapt_ts += latency(shape, horizon, width)
    fixed_p50, adapt_p50 = 1e3 * _percentile(fixed_ts, 50), 1e3 * _percentile(adapt_ts, 50)
    print(f"  {shape[0]}x{shape[1]} H={horizon} C={width}, {FIXED_ROUNDS} alternating rounds: learning "
          f"the person p50 {adapt_p50:.3f} ms, the fixed model {fixed_p50:.3f} ms "
          f"({adapt_p50 / fixed_p50:.2f}x)", flush=True)
    print(f"success over {TRIALS} simple GY trials with the simulated person (9x15, H={HORIZON}):")
    ours_success, ours_times = run_trials(ours, f"placemate (C={WIDTH})")
    pouct_success, pouct_times = run_trials(pouct(POUCT_SIMS),
                                            f"pomdp_py POUCT ({POUCT_SIMS} simulations)")
    ours_p50 = 1e3 * _percentile(ours_times, 50)
    pouct_p50 = 1e3 * _percentile(pouct_times, 50)
    ratio = pouct_p50 / ours_p50 if ours_p50 > 0 else math.inf
    print(f"  placemate: success {ours_success:.1%}, p50 {ours_p50:.3f} ms per decision")
    print(f"  POUCT:     success {pouct_success:.1%}, p50 {pouct_p50:.3f} ms per decision")
    print(f"  POUCT takes {ratio:.0f}x our time per decision (target >= 10x at no lower success: "
          f"{'met' if ratio >= 10 and ours_success >= pouct_success else 'MISSED'})")
    return {
        "planner": rows,
        "pomdp_py": {"p50_ms": round(pouct_p50, 4), "success": pouct_success,
                     "simulations": POUCT_SIMS},
        "placemate": {"success": ours_success, "p50_ms": round(ours_p50, 4),
                      "horizon": HORIZON, "width": WIDTH},
        "ratio": round(ratio, 2),
        "fixed_model": {"grid": list(shape), "horizon": horizon, "width": width,
                        "p50_ms": round(fixed_p50, 4), "adapt_p50_ms": round(adapt_p50, 4),
                        "ratio": round(adapt_p50 / fixed_p50, 3)},
    }


if __name__ == "__main__":
    bench()
