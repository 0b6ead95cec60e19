"""Learning the person in front of the robot: the pointing offset and spread as a latent
variable beside the goal, within a trial, and the profile update at a trial's end.

`JointBelief` is the belief over (pointing hypothesis, goal cell): a (K, n) array whose
rows are the hypotheses of `profile.hypothesis_arrays()` (an offset (dx, dy) and a spread σ)
and whose columns are the goal cells. Pointing is scored under each hypothesis; answers
and references do not depend on it, but by moving the goal they move the hypotheses: a
"yes" over a cell says where the goal is, and the person's pointings around it then say
how they point. The planner plans on the goal marginal. The person's yes/no error rate ε_a
is not taken as known within a trial: under each goal the trial's answers so far are right or
wrong, and the next answer's likelihood is ε_a's Beta predictive given them (the profile's
counts as the prior), so a streak of yeses that every other goal calls wrong counts for less
than as many independent ones.

`learn` replays a finished trial's observations (all kinds, whatever the configuration:
the profile is about the person) through a `JointBelief` started from the profile, and
returns the profile with the posterior over the hypotheses and the error counts updated
by each answer's and reference's posterior probability of having been wrong.
docs/planner.md ("The person's profile") has the equations.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from placemate.processes.planner.model import ModelConfig, Observation, PlacementModel
from placemate.processes.planner.profile import ERROR_BOUNDS, OFFSETS, SPREADS, PersonProfile
from placemate.runtime.grid import XY, Cell, Grid


@dataclass(frozen=True)
class Evidence:
    """One step of a trial as the person gave it: the whole observation, the cell its yes/no
    is about (the last hover) and where the held object was."""

    obs: Observation
    hovered: Cell | None
    held_xy: XY | None


def person_model(model: PlacementModel, profile: PersonProfile) -> PlacementModel:
    """The model with this person's estimates: spread (for the solver's lookahead), ε_a,
    ε_r and how often they answer."""
    c = dataclasses.replace(model.config, sigma=profile.spread(), answer_error=profile.answer_error,
                            ref_error=profile.ref_error, answer_rate=profile.answer_rate)
    return PlacementModel(model.grid, model.objects, c)


@lru_cache(maxsize=16)
def _inside(side: float, margin: float, centres: tuple[float, ...], offsets: tuple[float, ...],
            spreads: tuple[float, ...]) -> np.ndarray:
    """(offsets, spreads, centres): the mass of N(centre + offset, spread²) within
    [-margin, side + margin], one axis of the calibrated model's M(λ) shifted by the offset."""
    def inside(c: float, s: float) -> float:
        root2 = math.sqrt(2.0) * s
        return 0.5 * (math.erf((side + margin - c) / root2) - math.erf((-margin - c) / root2))

    out: np.ndarray = np.maximum(np.array(
        [[[inside(c + o, s) for c in centres] for s in spreads] for o in offsets]), 1e-12)
    return out


class JointBelief:
    """The belief over (hypothesis, goal cell), updated as `PlacementModel.update` updates
    the goal belief: the transition (the goal moves, the hypothesis stays), then Bayes.

    The hypotheses are the product of offsets along x, offsets along y and spreads (K of
    them, x major), so a pointing's likelihood factorises over the axes: two small tables
    per pointing and one product over the (K, n) array."""

    def __init__(self, model: PlacementModel, xs: Sequence[float], ys: Sequence[float],
                 spreads: Sequence[float], prior: np.ndarray,
                 answer_errors: tuple[float, float] | None = None) -> None:
        self.model = model
        # The Beta pseudo-counts (wrong, right) of the person's yes/no errors (None: the
        # model's fixed ε_a); per goal cell, the trial's answers that goal makes wrong / right.
        self.answer_errors = answer_errors
        self.wrong = np.zeros(model.n)
        self.right = np.zeros(model.n)
        grid: Grid = model.grid
        k = len(xs) * len(ys) * len(spreads)
        if prior.shape != (k,):
            raise ValueError(f"prior: expected {k} weights, got shape {prior.shape}")
        self.prior = prior / prior.sum()
        self.w = self.prior[:, None] * model.uniform()[None, :]
        self._marginal: np.ndarray = self.w.sum(axis=0)
        gx, gy = grid.shape
        cx = tuple((i + 0.5) * grid.size[0] / gx for i in range(gx))
        cy = tuple((i + 0.5) * grid.size[1] / gy for i in range(gy))
        s = np.asarray(spreads, dtype=float)
        c: ModelConfig = model.config
        # (1 - ε_p) N(p; c + δ, σ² I) / M + ε_p / area, with N and M factorised over the axes
        margin = c.pointing_margin
        mx = _inside(grid.size[0], margin, cx, tuple(xs), tuple(spreads))  # (Ox, S, Gx)
        my = _inside(grid.size[1], margin, cy, tuple(ys), tuple(spreads))  # (Oy, S, Gy)
        self.norm_x = ((1.0 - c.point_outlier) / (2.0 * math.pi * s**2))[None, :, None] / mx
        self.norm_y = 1.0 / my
        self.floor = c.point_outlier / (grid.size[0] * grid.size[1])
        self.cx, self.cy = np.asarray(cx), np.asarray(cy)
        self.xs, self.ys = np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)
        self.two_var = 2.0 * s**2
        self.shape = (len(xs), len(ys), len(spreads), gx, gy)

    @property
    def marginal(self) -> np.ndarray:
        """(n,) the goal belief."""
        return self._marginal

    @property
    def hypothesis_weights(self) -> np.ndarray:
        """(K,) the posterior over the hypotheses."""
        out: np.ndarray = self.w.sum(axis=1)
        return out

    def reset(self, belief: np.ndarray) -> None:
        """Start from a goal belief, the hypotheses at their prior (a resumed trial)."""
        self.w = self.prior[:, None] * (belief / belief.sum())[None, :]
        self._marginal = self.w.sum(axis=0)
        self.wrong[:] = 0.0
        self.right[:] = 0.0

    def pointing_lik(self, target: XY) -> np.ndarray:
        """(K, n) p(target | hypothesis, goal cell)."""
        ex = target[0] - self.cx[None, :] - self.xs[:, None]  # (Ox, Gx)
        ey = target[1] - self.cy[None, :] - self.ys[:, None]  # (Oy, Gy)
        fx = np.exp(-(ex * ex)[:, None, :] / self.two_var[None, :, None]) * self.norm_x
        fy = np.exp(-(ey * ey)[:, None, :] / self.two_var[None, :, None]) * self.norm_y
        ox, oy, ns, gx, gy = self.shape
        lik = fx.reshape(ox, 1, ns, gx, 1) * fy.reshape(1, oy, ns, 1, gy)
        lik += self.floor
        out: np.ndarray = lik.reshape(ox * oy * ns, gx * gy)
        return out

    def _agrees(self, obs: Observation, hovered: Cell | None) -> np.ndarray | None:
        """(n,) whether the step's yes/no is right if the goal is each cell (None: no answer
        to a hover, or ε_a taken as the model's)."""
        if self.answer_errors is None or obs.answer is None or hovered is None:
            return None
        out: np.ndarray = (np.arange(self.model.n) == self.model.grid.index(hovered)) == obs.answer
        return out

    def answer_lik(self, agrees: np.ndarray) -> np.ndarray:
        """(n,) p(answer | goal, the trial's answers so far): with ε_a unknown, Beta
        distributed, its predictive given the answers each goal makes wrong and right (so
        a streak of answers wrong under a goal makes the next one likelier wrong, too)."""
        assert self.answer_errors is not None
        wrong, right = self.answer_errors
        low, high = ERROR_BOUNDS
        eps = np.clip((wrong + self.wrong) / (wrong + right + self.wrong + self.right), low, high)
        out: np.ndarray = np.where(agrees, 1.0 - eps, eps)
        return out

    def posterior(self, obs: Observation, hovered: Cell | None, held_xy: XY | None) -> np.ndarray:
        """The joint after one step's observation, without committing it."""
        post = self.model.predict(self.w)
        agrees = self._agrees(obs, hovered)
        if agrees is not None:
            post *= self.answer_lik(agrees)[None, :]
            obs = dataclasses.replace(obs, answer=None)
        if obs.answer is not None or obs.refs:
            rest = self.model.loglik(dataclasses.replace(obs, pointing=None), hovered, held_xy)
            post *= np.exp(rest - rest.max())[None, :]
        if obs.pointing is not None:
            post *= self.pointing_lik(obs.pointing)
        total = post.sum()
        if not total > 0:
            out: np.ndarray = self.model.predict(self.w)
            return out
        post /= total
        return post

    def update(self, obs: Observation, hovered: Cell | None, held_xy: XY | None) -> None:
        self.w = self.posterior(obs, hovered, held_xy)
        self._marginal = self.w.sum(axis=0)
        agrees = self._agrees(obs, hovered)
        if agrees is not None:
            self.right += agrees
            self.wrong += ~agrees


def _cell_kernel(step: float, cell: float) -> np.ndarray:
    """The distribution, on the offset lattice, of a goal point's place in its cell relative
    to the centre (uniform over the cell's side `cell`)."""
    half = 0.5 * cell
    reach = int(math.ceil((half - 0.5 * step) / step - 1e-9))
    m = np.arange(-reach, reach + 1) * step
    mass = np.clip(np.minimum(m + 0.5 * step, half) - np.maximum(m - 0.5 * step, -half), 0.0, None)
    out: np.ndarray = mass / mass.sum()
    return out


def within_cell(weights: np.ndarray, grid: Grid) -> np.ndarray:
    """(K,) `weights` over the person's own offsets turned into weights over a trial's
    offsets: the model's goal is a cell centre and the person's a point anywhere in it, so a
    trial's pointings sit at the person's offset plus the goal's place in its cell. The
    same sum, on a likelihood of the trial's offset, gives the likelihood of the person's."""
    step = OFFSETS[1] - OFFSETS[0]
    w = weights.reshape(len(OFFSETS), len(OFFSETS), len(SPREADS))
    for axis, cell in enumerate(grid.cell_size):
        kernel = _cell_kernel(step, cell)
        r = len(kernel) // 2
        padded = np.pad(w, [(r, r) if a == axis else (0, 0) for a in range(3)])
        w = sum(kernel[i] * np.take(padded, range(i, i + len(OFFSETS)), axis=axis)
                for i in range(len(kernel)))
    out: np.ndarray = np.asarray(w).ravel()
    return out


def trial_belief(model: PlacementModel, profile: PersonProfile, identifiable: bool) -> JointBelief:
    """The joint belief a trial starts from. With answers or references (`identifiable`)
    over every hypothesis at the profile's weights, spread by where in its cell the goal may
    be (`within_cell`). With pointing alone a shifted aim cannot be told from a shifted
    goal, and a latent spread only slows the belief down, so the profile's estimates are
    taken as known: its median spread, and its mean offset on each axis where the profile
    is sure of it (`PersonProfile.sure_offset`; nothing in the trial could correct a wrong
    one)."""
    if identifiable:
        return JointBelief(model, OFFSETS, OFFSETS, SPREADS, within_cell(profile.weights, model.grid),
                           profile.answer_errors)
    ox, oy = profile.sure_offset()
    return JointBelief(model, (ox,), (oy,), (profile.spread(),), np.ones(1), profile.answer_errors)


def learn(profile: PersonProfile, model: PlacementModel,
          trace: Sequence[Evidence]) -> PersonProfile:
    """The profile after a trial: the posterior over the person's pointing hypotheses given
    all the trial's observations, and the Beta counts of wrong answers and references
    increased by each one's posterior probability of having been wrong (the E-step for ε_a
    and ε_r)."""
    if not trace:
        return profile
    joint = trial_belief(model, profile, identifiable=True)
    for e in trace:
        joint.update(e.obs, e.hovered, e.held_xy)
    # The trial's likelihood of its own offsets, then of the person's (`within_cell`).
    prior = joint.prior
    trial_lik = np.divide(joint.hypothesis_weights, prior, out=np.zeros_like(prior), where=prior > 0)
    likelihood = within_cell(trial_lik, model.grid)
    weights = profile.weights * likelihood
    b = joint.marginal
    a_wrong, a_right = profile.answer_errors
    r_false, r_true = profile.ref_errors
    answered, unanswered = profile.answers
    eps_r = model.config.ref_error
    for e in trace:
        if e.hovered is not None:
            h = model.grid.index(e.hovered)
            if e.obs.answer is None:
                unanswered += 1.0
            else:
                answered += 1.0
                # P(wrong | everything): a yes is wrong unless the goal is h; a no, if it is.
                wrong = 1.0 - float(b[h]) if e.obs.answer else float(b[h])
                a_wrong, a_right = a_wrong + wrong, a_right + 1.0 - wrong
        for r in e.obs.refs:
            xy = model.ref_xy(r.ref, e.held_xy)
            if xy is None:
                continue
            s = model.relation_membership(r.dir, xy)
            # p(stated | λ) = (1 - ε) s + ε (1 - s); the false part's share, over the belief
            false = float(b @ (eps_r * (1.0 - s) / (eps_r + (1.0 - 2.0 * eps_r) * s)))
            r_false, r_true = r_false + false, r_true + 1.0 - false
    return profile.with_trial(weights, (a_wrong, a_right), (r_false, r_true), (answered, unanswered))
