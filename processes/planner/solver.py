"""Belief sparse sampling over the placement POMDP's belief MDP (thesis §III-C, docs/planner.md).

From the current belief, every applicable action is scored to a finite horizon H:
PLACE is terminal and its expected reward is exact; WAIT and HOVER get their exact expected
immediate reward plus the discounted mean value of C child beliefs, each the Bayes update
after an observation drawn from the model's generative side (only the kinds the
configuration uses: G, GY, GYR). HOVER and PLACE apply only at the belief's argmax cell (or
its top x fraction of cells), among the cells the arm can reach.

A whole tree level is one batch: the beliefs of all its nodes form an (N, n) array, and the
goal samples, observations and posteriors of all their children are computed with a few
array operations (no Python loop over nodes, actions or cells). The exact mode replaces the
C samples with every discrete observation and its probability (for small problems).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from placemate.processes.planner.model import (
    GAMMA,
    REWARD_PLACE_BAD,
    REWARD_PLACE_GOOD,
    REWARD_WAIT,
    PlacementModel,
)
from placemate.runtime.grid import XY, Cell

KINDS = ("G", "GY", "GYR")
PLACE_MIN = {"calibrated": 0.95, "paper": 0.0}
N_DIRS = 6


@dataclass(frozen=True)
class SolverConfig:
    horizon: int = 2
    width: int = 8
    top_x: float = 0.0  # 0: only the argmax cell; else the top fraction of cells
    exact: bool = False
    seed: int = 0
    # PLACE applies only where the belief is at least this; None: the profile's default
    # (PLACE_MIN: 0.95 calibrated, 0 paper, which has no such precondition).
    place_min: float | None = None


    def __post_init__(self) -> None:
        if not 1 <= self.horizon <= 8:
            raise ValueError(f"horizon: must be 1..8, got {self.horizon}")
        if not 1 <= self.width <= 100_000:
            raise ValueError(f"width: must be 1..100000, got {self.width}")
        if not 0.0 <= self.top_x <= 1.0:
            raise ValueError(f"top_x: a fraction of the cells in [0, 1], got {self.top_x}")
        if self.place_min is not None and not 0.0 <= self.place_min <= 1.0:
            raise ValueError(f"place_min: a probability in [0, 1], got {self.place_min}")
        if not 0 <= self.seed < 2**63:
            raise ValueError(f"seed: must be a non-negative integer, got {self.seed}")


@dataclass(frozen=True)
class Decision:
    """The chosen action: kind "wait" | "hover" | "place", its cell, and its value."""

    kind: str
    cell: Cell | None
    value: float


class Solver:
    """`decide(belief, held_xy)` for one model and configuration kinds ("G", "GY", "GYR").
    `valid` (Gx, Gy) bool, if given, limits HOVER and PLACE to reachable cells."""

    def __init__(self, model: PlacementModel, config: SolverConfig | None = None,
                 kinds: str = "GYR", valid: np.ndarray | None = None) -> None:
        if kinds not in KINDS:
            raise ValueError(f"kinds: must be one of {', '.join(KINDS)}; got {kinds!r}")
        self.model = model
        self.config = config if config is not None else SolverConfig()
        self.kinds = kinds
        self.use_answers = "Y" in kinds
        self.use_refs = "R" in kinds
        self.rng = np.random.default_rng(self.config.seed)
        n = model.n
        self.n = n
        self.m = 1 if self.config.top_x <= 0 else max(1, math.ceil(self.config.top_x * n))
        self.valid_mask: np.ndarray | None = None
        if valid is not None:
            v = np.asarray(valid, dtype=bool)
            if v.shape != model.grid.shape:
                raise ValueError(f"valid: expected shape {model.grid.shape}, got {v.shape}")
            if not v.any():
                raise ValueError("valid: no cell is reachable")
            self.valid_mask = v.ravel()
            self.m = min(self.m, int(v.sum()))
        self.m = min(self.m, n)
        self.hover_good, self.hover_bad = model.hover_rewards(self.config.horizon)
        pm = self.config.place_min
        self.place_min = PLACE_MIN[model.config.profile] if pm is None else pm
        mc = model.config
        self.point_rate = mc.point_rate
        self.answer_rate = mc.answer_rate if self.use_answers else 0.0
        self.refer_rate = mc.refer_rate if self.use_refs else 0.0
        lik, gen = model.pointing_table
        # Row -1 (index n) of each likelihood table means "no such observation": all ones.
        self.point_lik = np.vstack([lik, np.ones((1, n))])
        self.point_gen = gen
        self.point_gen_cum = np.cumsum(gen, axis=1)
        self.answer_lik = model.answer_tables()
        self.yes_hit, self.yes_miss = model.answer_generative
        if self.use_refs:
            obj = model.object_relation_table
            self.n_obj_rel = obj.shape[0]
            self.obj_lik = np.vstack([obj, np.ones((1, n))])
            robot = model.robot_relation_table()  # (n, 6, n)
            ext = np.ones((n + 1, N_DIRS + 1, n))
            ext[:n, :N_DIRS] = robot
            self.robot_lik = ext  # [held cell or n for none, dir or 6 for none, goal]
        self.cells_ar = np.arange(n)

    # --- public ---

    def decide(self, belief: np.ndarray, held_xy: XY | None,
               place_min: float | None = None) -> Decision:
        """The action for `belief`; `place_min`, if given, is this decision's PLACE
        precondition in place of the configured one (the step limit's falling threshold)."""
        self.model.check_belief(belief)
        b = (belief / belief.sum())[None, :]
        held = np.array([-1 if held_xy is None else self.model.grid.index(
            self.model.grid.cell_of(held_xy))])
        pm = self.place_min if place_min is None else place_min
        _, q, cand = self._value(b, held, self.config.horizon, pm)
        best = int(np.argmax(q[0]))
        value = float(q[0, best])
        m = cand.shape[1]
        if best == 0:
            return Decision("wait", None, value)
        if best <= m:
            return Decision("hover", self.model.grid.cell(int(cand[0, best - 1])), value)
        return Decision("place", self.model.grid.cell(int(cand[0, best - 1 - m])), value)

    def q_values(self, belief: np.ndarray, held_xy: XY | None) -> np.ndarray:
        """Q of [wait, hover at each candidate, place at each candidate] (for tests)."""
        b = (belief / belief.sum())[None, :]
        held = np.array([-1 if held_xy is None else self.model.grid.index(
            self.model.grid.cell_of(held_xy))])
        _, q, _ = self._value(b, held, self.config.horizon, self.place_min)
        out: np.ndarray = q[0]
        return out

    # --- the tree, one level per call ---

    def _candidates(self, b: np.ndarray) -> np.ndarray:
        scored = b if self.valid_mask is None else np.where(self.valid_mask, b, -1.0)
        if self.m == 1:
            out: np.ndarray = np.argmax(scored, axis=1)[:, None]
            return out
        out = np.argsort(-scored, axis=1, kind="stable")[:, : self.m]
        return out

    def _value(self, b: np.ndarray, held: np.ndarray, depth: int,
               place_min: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Values (N,), Q (N, 1 + 2m) and candidate cells (N, m) of N beliefs (N, n), PLACE
        applying from `place_min` on."""
        nodes = b.shape[0]
        cand = self._candidates(b)
        bc = np.take_along_axis(b, cand, axis=1)
        q_place = REWARD_PLACE_GOOD * bc + REWARD_PLACE_BAD * (1.0 - bc)
        if place_min > 0:
            q_place = np.where(bc >= place_min, q_place, -np.inf)
        q_hover = self.hover_good * bc + self.hover_bad * (1.0 - bc)
        q_wait = np.full((nodes, 1), REWARD_WAIT)
        if depth > 1:
            prior = self.model.predict(b)
            hov = np.concatenate([np.full((nodes, 1), -1), cand], axis=1)  # (N, A)
            child_held = np.where(hov >= 0, hov, held[:, None])
            if self.config.exact:
                child_b, weights = self._children_exact(prior, hov, child_held)
            else:
                child_b, weights = self._children_sampled(prior, hov, child_held)
            k = weights.shape[2]
            flat_w = weights.reshape(-1)
            keep = flat_w > 0
            child_v = np.zeros(flat_w.shape[0])
            flat_held = np.broadcast_to(child_held[:, :, None], weights.shape).reshape(-1)
            if keep.any():
                child_v[keep] = self._value(child_b.reshape(-1, self.n)[keep], flat_held[keep],
                                            depth - 1, place_min)[0]
            future = (weights * child_v.reshape(nodes, -1, k)).sum(axis=2)
            q_wait = q_wait + GAMMA * future[:, :1]
            q_hover = q_hover + GAMMA * future[:, 1:]
        q = np.concatenate([q_wait, q_hover, q_place], axis=1)
        return q.max(axis=1), q, cand

    def _posterior(self, prior: np.ndarray, lik: np.ndarray) -> np.ndarray:
        """Normalise prior * lik over the last axis; an impossible observation keeps the prior."""
        post = prior * lik
        total = post.sum(axis=-1, keepdims=True)
        safe = np.where(total > 0, total, 1.0)
        out: np.ndarray = np.where(total > 0, post / safe, prior)
        return out

    def _children_sampled(self, prior: np.ndarray, hov: np.ndarray,
                          child_held: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """C children per (node, action): (N, A, C, n) posteriors and (N, A, C) weights 1/C.
        The goal and pointing samples are shared by a node's actions (common random numbers)."""
        rng = self.rng
        nodes, actions = hov.shape
        width = self.config.width
        n = self.n
        cum = np.cumsum(prior, axis=1)
        u = rng.random((nodes, width)) * cum[:, -1:]
        goal = np.minimum((cum[:, None, :] < u[:, :, None]).sum(axis=2), n - 1)  # (N, C)
        pointed = rng.random((nodes, width)) < self.point_rate
        u = rng.random((nodes, width))
        target = np.minimum((self.point_gen_cum[goal] < u[:, :, None]).sum(axis=2), n - 1)
        target = np.where(pointed, target, n)
        lik = np.broadcast_to(self.point_lik[target][:, None], (nodes, actions, width, n))
        if self.answer_rate > 0:
            hovered = hov[:, 1:, None]  # (N, m, 1)
            hit = goal[:, None, :] == hovered
            says_yes = rng.random(hit.shape) < np.where(hit, self.yes_hit, self.yes_miss)
            answered = rng.random(hit.shape) < self.answer_rate
            at_hover = self.cells_ar == hovered[..., None]  # (N, m, 1, n)
            ans = says_yes.astype(int)[..., None]
            ans_lik = np.where(at_hover, self.answer_lik[ans, 1], self.answer_lik[ans, 0])
            ans_lik = np.where(answered[..., None], ans_lik, 1.0)
            lik = np.concatenate([lik[:, :1], lik[:, 1:] * ans_lik], axis=1)
        if self.refer_rate > 0:
            lik = lik * self._sampled_ref_lik(goal, child_held)
        return self._posterior(prior[:, None, None, :], lik), np.full(
            (nodes, actions, width), 1.0 / width)

    def _ref_weights(self, goal_lik_obj: np.ndarray, goal_lik_robot: np.ndarray,
                     child_held: np.ndarray) -> np.ndarray:
        """Unnormalised p(relation | goal) over [object relations, robot relations]."""
        robot = goal_lik_robot * (child_held >= 0)[..., None, None]
        return np.concatenate([goal_lik_obj, robot], axis=-2)

    def _sampled_ref_lik(self, goal: np.ndarray, child_held: np.ndarray) -> np.ndarray:
        """(N, A, C, n) likelihood rows of one sampled relation per child (or none)."""
        rng = self.rng
        nodes, actions = child_held.shape
        width = goal.shape[1]
        n_obj = self.n_obj_rel
        # p(relation | goal, held) for each child: (N, A, C, R)
        w_obj = np.broadcast_to(self.obj_lik[:n_obj, goal].transpose(1, 2, 0)[:, None],
                                (nodes, actions, width, n_obj))
        w_rob = self.robot_lik[child_held[:, :, None], :N_DIRS, goal[:, None, :]]  # (N, A, C, 6)
        w_rob = w_rob * (child_held >= 0)[:, :, None, None]
        w = np.concatenate([w_obj, w_rob], axis=3)
        cum = np.cumsum(w, axis=3)
        total = cum[..., -1]
        refers = (rng.random(total.shape) < self.refer_rate) & (total > 0)
        u = rng.random(total.shape) * total
        rel = np.minimum((cum < u[..., None]).sum(axis=3), w.shape[3] - 1)
        obj_row = np.where(refers & (rel < n_obj), rel, n_obj)
        rob_dir = np.where(refers & (rel >= n_obj), rel - n_obj, N_DIRS)
        held_row = np.where(child_held >= 0, child_held, self.n)[:, :, None]
        out: np.ndarray = self.obj_lik[obj_row] * self.robot_lik[held_row, rob_dir]
        return out

    def _children_exact(self, prior: np.ndarray, hov: np.ndarray,
                        child_held: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Every discrete observation per (node, action): pointing cell or none x answer
        none/no/yes x relation or none, with its probability under the prior."""
        nodes, actions = hov.shape
        n = self.n
        # Pointing: options [cell 0..n-1, none]; p(option | goal) (J, n), likelihood (J, n).
        p_point = np.vstack([self.point_rate * self.point_gen.T,
                             np.full((1, n), 1.0 - self.point_rate)])
        l_point = self.point_lik
        # Answers: options [none, no, yes] per (node, action): (N, A, 3, n).
        hit = self.cells_ar == hov[:, :, None]  # (N, A, n); all False for WAIT
        is_hover = (hov >= 0)[:, :, None]
        rate = np.where(is_hover, self.answer_rate, 0.0)
        py = np.where(hit, self.yes_hit, self.yes_miss)
        p_ans = np.stack([np.broadcast_to(1.0 - rate, py.shape), rate * (1.0 - py), rate * py], axis=2)
        l_ans = np.stack([np.ones_like(py),
                          np.where(hit, self.answer_lik[0, 1], self.answer_lik[0, 0]),
                          np.where(hit, self.answer_lik[1, 1], self.answer_lik[1, 0])], axis=2)
        # Relations: options [none, object relations..., robot relations...]: (N, A, R+1, n).
        if self.refer_rate > 0:
            n_obj = self.n_obj_rel
            obj = np.broadcast_to(self.obj_lik[:n_obj], (nodes, actions, n_obj, n))
            held_row = np.where(child_held >= 0, child_held, n)
            rob = self.robot_lik[held_row, :N_DIRS]  # (N, A, 6, n)
            w = self._ref_weights(obj, rob, child_held)
            total = w.sum(axis=2, keepdims=True)
            speaks = np.where(total > 0, self.refer_rate, 0.0)
            p_ref = np.concatenate([1.0 - speaks, speaks * w / np.where(total > 0, total, 1.0)],
                                   axis=2)
            l_ref = np.concatenate([np.ones((nodes, actions, 1, n)), obj, rob], axis=2)
        else:
            p_ref = np.ones((nodes, actions, 1, n))
            l_ref = p_ref
        joint = (prior[:, None, None, None, None, :]
                 * p_point[None, None, :, None, None, :]
                 * p_ans[:, :, None, :, None, :]
                 * p_ref[:, :, None, None, :, :])
        weights = joint.sum(axis=-1).reshape(nodes, actions, -1)
        lik = (l_point[None, None, :, None, None, :]
               * l_ans[:, :, None, :, None, :]
               * l_ref[:, :, None, None, :, :])
        post = self._posterior(prior[:, None, None, None, None, :], lik)
        return post.reshape(nodes, actions, -1, n), weights
