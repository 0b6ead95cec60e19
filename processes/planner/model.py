"""The placement POMDP (thesis §III): belief, transition, observations, rewards.

Pure numpy, no bus. The hidden variable is the goal cell; a belief is an (n,) float array
over the cells in row-major order (cell [ix, iy] is index ix*Gy + iy).

Two likelihood profiles:
- `paper`: the thesis's equations (6), (7), (9) as printed, and every pointing frame counted.
- `calibrated` (default): proper conditionals p(o | goal) with stated error rates, soft
  relation boundaries where the reference's cell ends, one aggregated gesture observation
  per step.

Besides the likelihoods the update uses, the model offers the generative side the solver
samples from (what a person in a given goal cell would say or point at), precomputed as
tables over the cells so that whole tree levels can be handled with a few array operations.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from placemate.runtime.grid import XY, Cell, Grid
from placemate.runtime.messages import DIRECTIONS, ROBOT_REF, Ref

PROFILES = ("calibrated", "paper")

# Rewards (thesis Table II; hovers for horizons above 1 from §III-C).
REWARD_PLACE_GOOD = 5.0
REWARD_PLACE_BAD = -20.0
REWARD_WAIT = -3.0
REWARD_HOVER_H1 = (4.0, -2.0)  # (over the goal, elsewhere) for horizon 1
REWARD_HOVER = (-1.0, -2.0)  # for longer horizons
GAMMA = 0.9
# Left, right, front and behind hold from this fraction of a cell's side beyond the
# reference (`_soft_membership`): half a cell, where the reference's own cell ends.
RELATION_MARGIN = 0.5


@dataclass(frozen=True)
class ModelConfig:
    """The model's parameters. Error rates apply to the `calibrated` profile; the `paper`
    profile uses the thesis's printed constants (0.99 / 0.01)."""

    profile: str = "calibrated"
    k: float = 0.995  # probability the goal stays put per step (eq. 2)
    sigma: float = 0.12  # pointing spread, metres (eq. 13)
    point_outlier: float = 0.1  # a step's pointing target is unrelated to the goal
    answer_error: float = 0.1  # a yes/no is the wrong one (misspoken or misheard)
    ref_error: float = 0.1  # a stated relation does not hold for the goal
    softness: float = 0.04  # metres over which a left/right/front/behind boundary fades
    # metres: pointings this far off the table are reported and count (the planner's
    # `pointing_margin`), so a target's density is truncated there, not at the table's edge
    pointing_margin: float = 0.15
    # How often the simulated person (in the solver's lookahead) gives each kind.
    point_rate: float = 0.9
    answer_rate: float = 0.9
    refer_rate: float = 0.5

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise ValueError(f"profile: must be one of {', '.join(PROFILES)}; got {self.profile!r}")
        if not 0.0 < self.k <= 1.0:
            raise ValueError(f"k: must be in (0, 1], got {self.k}")
        if not (math.isfinite(self.sigma) and self.sigma > 0):
            raise ValueError(f"sigma: must be positive metres, got {self.sigma}")
        if not (math.isfinite(self.pointing_margin) and 0.0 <= self.pointing_margin <= 1.0):
            raise ValueError(f"pointing_margin: must be within 0..1 metres, got {self.pointing_margin}")
        if not (math.isfinite(self.softness) and self.softness > 0):
            raise ValueError(f"softness: must be positive metres, got {self.softness}")
        for name in ("point_outlier", "answer_error", "ref_error"):
            v = getattr(self, name)
            if not 0.0 < v < 0.5:
                raise ValueError(f"{name}: an error rate must be in (0, 0.5), got {v}")
        for name in ("point_rate", "answer_rate", "refer_rate"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name}: a rate must be in [0, 1], got {v}")


@dataclass(frozen=True)
class Observation:
    """One step's observation: the aggregated pointing target (and how many frames it
    aggregates, which only the `paper` profile counts), a yes/no about the hovered cell,
    and referring relations."""

    pointing: XY | None = None
    answer: bool | None = None
    refs: tuple[Ref, ...] = ()
    pointing_frames: int = 1

    def __post_init__(self) -> None:
        if self.pointing is not None and (
            len(self.pointing) != 2 or not all(math.isfinite(v) for v in self.pointing)
        ):
            raise ValueError(f"pointing: needs two finite metres [x, y], got {self.pointing}")
        if self.answer is not None and not isinstance(self.answer, bool):
            raise ValueError(f"answer: must be true, false or none, got {self.answer!r}")
        for i, r in enumerate(self.refs):
            if r.dir not in DIRECTIONS:
                raise ValueError(f"refs[{i}].dir: must be one of {', '.join(DIRECTIONS)}; got {r.dir!r}")
        if self.pointing_frames < 1:
            raise ValueError(f"pointing_frames: must be >= 1, got {self.pointing_frames}")


@dataclass
class PlacementModel:
    """The POMDP over one grid and scene. `objects` maps names to table xy."""

    grid: Grid
    objects: Mapping[str, XY]
    config: ModelConfig = field(default_factory=ModelConfig)

    def __post_init__(self) -> None:
        for name, xy in self.objects.items():
            if name == ROBOT_REF:
                raise ValueError(f"objects: {ROBOT_REF!r} is reserved for the held object")
            if len(xy) != 2 or not all(math.isfinite(v) for v in xy):
                raise ValueError(f"objects.{name}: needs two finite metres [x, y], got {xy}")
        self.object_names: tuple[str, ...] = tuple(self.objects)
        self.n = self.grid.n
        self._robot_tables: np.ndarray | None = None

    # --- belief basics ---

    def uniform(self) -> np.ndarray:
        return np.full(self.n, 1.0 / self.n)

    def predict(self, belief: np.ndarray) -> np.ndarray:
        """Eq. 2 for WAIT and HOVER: stay with k, else move uniformly to another cell.
        Works on (..., n) arrays."""
        n = self.n
        if n == 1:
            return belief.copy()
        k = self.config.k
        moved = (1.0 - k) / (n - 1)
        out: np.ndarray = (k - moved) * belief
        out += moved * belief.sum(axis=-1, keepdims=True)
        return out

    def check_belief(self, belief: np.ndarray) -> None:
        if belief.shape != (self.n,):
            raise ValueError(f"belief: expected shape ({self.n},), got {belief.shape}")
        if not np.all(np.isfinite(belief)) or belief.min() < 0 or not belief.sum() > 0:
            raise ValueError("belief: must be finite, non-negative and not all zero")

    # --- likelihoods of one step's observation (as log-likelihoods over the cells) ---

    def pointing_loglik(self, target: XY, frames: int = 1) -> np.ndarray:
        """log p(target | goal cell) up to a constant."""
        d2 = ((self.grid.centers - np.asarray(target, dtype=float)) ** 2).sum(axis=1)
        log_gauss = -d2 / (2.0 * self.config.sigma**2)
        if self.config.profile == "paper":
            # Eq. 10 per tracked frame: a step of f frames at one target counts f times.
            out: np.ndarray = float(frames) * log_gauss
            return out
        out = np.log(self._calibrated_pointing(np.exp(log_gauss)))
        return out

    @cached_property
    def on_table(self) -> np.ndarray:
        """(n,) the mass of N(cell centre, sigma^2 I) that falls on the table. A person aims
        at the table, not past it (and the tracker drops targets more than a few centimetres
        off it), so near an edge the reported targets lean inward; dividing by this mass makes
        the calibrated pointing density a proper conditional."""
        sigma = self.config.sigma
        root2 = math.sqrt(2.0) * sigma

        m = self.config.pointing_margin

        def inside(centre: float, side: float) -> float:
            return 0.5 * (math.erf((side + m - centre) / root2) - math.erf((-m - centre) / root2))

        g = self.grid
        dx, dy = g.cell_size
        mx = np.array([inside((i + 0.5) * dx, g.size[0]) for i in range(g.shape[0])])
        my = np.array([inside((i + 0.5) * dy, g.size[1]) for i in range(g.shape[1])])
        out: np.ndarray = np.outer(mx, my).ravel()
        return out

    def _calibrated_pointing(self, gauss: np.ndarray) -> np.ndarray:
        """(1 - eps) N(p; c, sigma^2 I) / on_table + eps / table area, from the unnormalised
        Gaussian factor exp(-d^2 / 2 sigma^2) over the goal cells (last axis)."""
        c = self.config
        density = gauss / (2.0 * math.pi * c.sigma**2 * self.on_table)
        area = self.grid.size[0] * self.grid.size[1]
        out: np.ndarray = (1.0 - c.point_outlier) * density + c.point_outlier / area
        return out

    def answer_lik(self, answer: bool, hovered_index: int) -> tuple[float, float]:
        """(likelihood at the hovered cell, likelihood elsewhere) of a yes/no."""
        n = self.n
        if self.config.profile == "paper":
            # Eqs. 6 and 7 as printed.
            if answer:
                return 0.99, 0.01 / max(n - 1, 1)
            return 0.01, 0.99 / max(n - 1, 1)
        e = self.config.answer_error
        return (1.0 - e, e) if answer else (e, 1.0 - e)

    def relation_membership(self, direction: str, ref_xy: XY) -> np.ndarray:
        """How far each cell satisfies "goal is `direction` of the point `ref_xy`", 0..1:
        hard cell tests under `paper`, soft boundaries under `calibrated`."""
        out: np.ndarray = self.relation_memberships(direction, np.asarray([ref_xy], float))[0]
        return out

    def relation_memberships(self, direction: str, refs: np.ndarray) -> np.ndarray:
        """`relation_membership` for m reference points (m, 2) at once: (m, n)."""
        g = self.grid
        if self.config.profile == "paper":
            ref_cells = g.cells_of(refs)
            rx, ry = ref_cells[:, :1], ref_cells[:, 1:]
            ix, iy = g.cells[:, 0][None, :], g.cells[:, 1][None, :]
            if direction not in _HARD_RELATIONS:
                raise ValueError(f"dir: must be one of {', '.join(DIRECTIONS)}; got {direction!r}")
            out: np.ndarray = _HARD_RELATIONS[direction](ix - rx, iy - ry).astype(float)
            return out
        return _soft_membership(direction, g.centers, refs, self.config.softness, g.cell_size)

    def relation_lik_from_membership(self, s: np.ndarray) -> np.ndarray:
        """p(relation stated | goal) from the membership (eq. 9, or its calibrated form)."""
        if self.config.profile == "paper":
            out: np.ndarray = np.where(s > 0.5, 0.99, 0.01 / max(self.n - 1, 1))
            return out
        e = self.config.ref_error
        out = e + (1.0 - 2.0 * e) * s
        return out

    def ref_xy(self, ref: str, held_xy: XY | None) -> XY | None:
        """The point a relation refers to, or None if it cannot be resolved."""
        if ref == ROBOT_REF:
            return held_xy
        xy = self.objects.get(ref)
        return None if xy is None else (float(xy[0]), float(xy[1]))

    def loglik(self, obs: Observation, hovered: Cell | None, held_xy: XY | None) -> np.ndarray:
        """log p(obs | goal cell) over the cells, up to a constant. An answer without a
        hovered cell, or a relation to an unknown reference, carries no information."""
        out = np.zeros(self.n)
        if obs.pointing is not None:
            out += self.pointing_loglik(obs.pointing, obs.pointing_frames)
        if obs.answer is not None and hovered is not None:
            h = self.grid.index(hovered)
            hit, miss = self.answer_lik(obs.answer, h)
            lik = np.full(self.n, miss)
            lik[h] = hit
            out += np.log(lik)
        for r in obs.refs:
            xy = self.ref_xy(r.ref, held_xy)
            if xy is None:
                continue
            out += np.log(self.relation_lik_from_membership(self.relation_membership(r.dir, xy)))
        return out

    def update(self, belief: np.ndarray, obs: Observation, hovered: Cell | None,
               held_xy: XY | None) -> np.ndarray:
        """One step of Bayes: the transition (eq. 2), then the observation (eq. 5)."""
        self.check_belief(belief)
        prior = self.predict(belief / belief.sum())
        ll = self.loglik(obs, hovered, held_xy)
        post = prior * np.exp(ll - ll.max())
        total = post.sum()
        if not total > 0:
            return prior
        out: np.ndarray = post / total
        return out

    # --- rewards ---

    @staticmethod
    def hover_rewards(horizon: int) -> tuple[float, float]:
        return REWARD_HOVER_H1 if horizon <= 1 else REWARD_HOVER

    # --- the generative side, as tables for the solver ---

    @cached_property
    def pointing_table(self) -> tuple[np.ndarray, np.ndarray]:
        """(lik, gen): lik[j] is the likelihood over goal cells of a pointing target at
        cell j's centre (one aggregated frame); gen[g] is the distribution of the cell a
        person whose goal is g points at (lik normalised over j)."""
        c = self.grid.centers
        d2 = ((c[:, None, :] - c[None, :, :]) ** 2).sum(axis=2)
        gauss = np.exp(-d2 / (2.0 * self.config.sigma**2))
        if self.config.profile == "paper":
            lik = gauss / (2.0 * math.pi * self.config.sigma**2)
        else:
            lik = self._calibrated_pointing(gauss)
        gen = lik.T / lik.T.sum(axis=1, keepdims=True)
        return lik, gen

    @property
    def answer_generative(self) -> tuple[float, float]:
        """(p(yes | goal hovered), p(yes | goal elsewhere)) for the simulated person; under
        `paper` eqs. 6, 7 normalised over {yes, no}."""
        if self.config.profile == "paper":
            return 0.99, 0.01
        e = self.config.answer_error
        return 1.0 - e, e

    def answer_tables(self) -> np.ndarray:
        """(2, 2): [answer (0 = no, 1 = yes), hit (0 = elsewhere, 1 = hovered)] likelihoods."""
        no_hit, no_miss = self.answer_lik(False, 0)
        yes_hit, yes_miss = self.answer_lik(True, 0)
        return np.array([[no_miss, no_hit], [yes_miss, yes_hit]])

    @cached_property
    def object_relation_table(self) -> np.ndarray:
        """(6 * objects, n) likelihoods of each (direction, object) relation, direction-major
        within each object: row = obj * 6 + dir."""
        rows = [
            self.relation_lik_from_membership(self.relation_membership(d, self.objects[name]))
            for name in self.object_names
            for d in DIRECTIONS
        ]
        if not rows:
            return np.zeros((0, self.n))
        return np.array(rows)

    def robot_relation_table(self) -> np.ndarray:
        """(n_held_cells, 6, n): relation likelihoods relative to the held object at each
        cell centre (the attentive model inside the lookahead), built once."""
        if self._robot_tables is None:
            # The memberships depend only on the grid and the boundaries: shared by the
            # models of one grid (a trial's model carries its person's error rates).
            key = (self.grid, self.config.softness, self.config.profile)
            members = _ROBOT_MEMBERSHIPS.get(key)
            if members is None:
                c = self.grid.centers
                members = np.stack([self.relation_memberships(d, c) for d in DIRECTIONS], axis=1)
                _ROBOT_MEMBERSHIPS.clear()  # one grid at a time is the common case
                _ROBOT_MEMBERSHIPS[key] = members
            self._robot_tables = self.relation_lik_from_membership(members)
        return self._robot_tables

    def relation_names(self) -> list[Ref]:
        """The relations in the order of `object_relation_table` rows, then the 6 robot ones."""
        out = [Ref(d, name) for name in self.object_names for d in DIRECTIONS]
        return out + [Ref(d, ROBOT_REF) for d in DIRECTIONS]


_ROBOT_MEMBERSHIPS: dict[tuple[Grid, float, str], np.ndarray] = {}


def _sigmoid(x: np.ndarray) -> np.ndarray:
    out: np.ndarray = 0.5 * (1.0 + np.tanh(0.5 * x))
    return out


# The paper profile's cell tests, on the goal cell's offset (dix, diy) from the reference's.
_HARD_RELATIONS: dict[str, Callable[[np.ndarray, np.ndarray], np.ndarray]] = {
    "left": lambda dix, diy: diy < 0,
    "right": lambda dix, diy: diy > 0,
    "front": lambda dix, diy: dix > 0,
    "behind": lambda dix, diy: dix < 0,
    "on": lambda dix, diy: (dix == 0) & (diy == 0),
    "near": lambda dix, diy: (np.abs(dix) <= 1) & (np.abs(diy) <= 1),
}


def _soft_membership(direction: str, centers: np.ndarray, refs: np.ndarray, softness: float,
                     cell_size: tuple[float, float]) -> np.ndarray:
    """Soft spatial relations (directions are the person's: left = -y, right = +y,
    front = +x, behind = -x) of the (n, 2) cell centres to (m, 2) references: (m, n).
    Half-plane boundaries lie `RELATION_MARGIN` of a cell beyond the reference, where the
    reference's own cell ends when it is at a cell's centre (the paper's cell tests: the
    reference's cell is not to its own right), and fade over `softness` metres; `on` is a
    Gaussian of half a cell, `near` one of one cell."""
    dx = centers[None, :, 0] - refs[:, :1]
    dy = centers[None, :, 1] - refs[:, 1:]
    mx, my = RELATION_MARGIN * cell_size[0], RELATION_MARGIN * cell_size[1]
    if direction == "left":
        return _sigmoid((-dy - my) / softness)
    if direction == "right":
        return _sigmoid((dy - my) / softness)
    if direction == "front":
        return _sigmoid((dx - mx) / softness)
    if direction == "behind":
        return _sigmoid((-dx - mx) / softness)
    cell = max(cell_size)
    d2 = dx**2 + dy**2
    if direction == "on":
        out: np.ndarray = np.exp(-d2 / (2.0 * (0.5 * cell) ** 2))
        return out
    if direction == "near":
        out = np.exp(-d2 / (2.0 * cell**2))
        return out
    raise ValueError(f"dir: must be one of {', '.join(DIRECTIONS)}; got {direction!r}")
