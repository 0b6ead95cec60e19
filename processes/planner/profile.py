"""A person's profile: what the planner has learned about how one person points and speaks.

The pointing part is a distribution over a fixed set of hypotheses (an offset along x and y
and a spread, `HYPOTHESES`); the speech part is Beta counts of the person's wrong answers,
wrong references and answered hovers. A new person gets `PersonProfile.neutral()`. The
planner keeps one JSON file per person in its state folder (`ProfileStore`), replaced
atomically; a file it cannot read is reported and replaced by the neutral prior.
docs/planner.md states the model and its equations.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

VERSION = 2  # 2: offsets within +-0.16 m and the neutral prior's broad part
FOLDER = "people"  # under the planner's state folder

# The pointing hypotheses: offsets on a 4 cm lattice within +-16 cm per axis, two spreads. A
# trial's offset is the person's plus where in its cell the goal is (up to 6.3 cm,
# `adapt.within_cell`), so a person offset of 10 cm needs trial offsets of 16 cm.
OFFSETS = tuple(round(0.04 * i, 2) for i in range(-4, 5))
SPREADS = (0.12, 0.2)
# The neutral prior over the offsets: most people point about where they look (a narrow part,
# N(0, OFFSET_PRIOR_SD^2 I) on the lattice), and some by many centimetres (OFFSET_BROAD of
# the weight spread evenly over the lattice); the spreads as weighted.
OFFSET_PRIOR_SD = 0.015
OFFSET_BROAD = 0.3
SPREAD_PRIOR = (0.85, 0.15)
# A gesture-only trial applies the profile's mean offset on an axis from this many posterior
# standard deviations away from none (`PersonProfile.sure_offset`).
SURE_Z = 1.5
# Each trial's posterior is mixed with this much of the neutral prior before it becomes the
# next trial's prior: no hypothesis ever dies, so a person who changes is followed.
NEUTRAL_MIX = 0.02

# Beta priors (pseudo-counts) of the error rates and the answer rate, and their bounds: the
# pseudo-counts say how much a few errors move an estimate, and the bounds keep a yes/no and
# a reference worth at least a likelihood ratio of (1 - 0.3) / 0.3 = 2.3 however often
# the person erred. A new person's yes/no error rate is known least (10 pseudo-answers):
# within a trial it is taken as unknown under this prior (`adapt.JointBelief.answer_lik`).
ANSWER_ERROR_PRIOR = (1.2, 8.8)  # (wrong, right): mean 0.12
REF_ERROR_PRIOR = (2.0, 18.0)  # (false, true): mean 0.1
ERROR_BOUNDS = (0.04, 0.3)
ANSWER_PRIOR = (9.0, 1.0)  # (answered, unanswered hovers): mean 0.9
ANSWER_BOUNDS = (0.3, 1.0)


def hypothesis_arrays() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(dx, dy, sigma), each (K,), in the order of `PersonProfile.weights`: offset x major,
    then offset y, then spread."""
    dx, dy, s = np.meshgrid(np.asarray(OFFSETS), np.asarray(OFFSETS), np.asarray(SPREADS),
                            indexing="ij")
    return dx.ravel(), dy.ravel(), s.ravel()


def neutral_weights() -> np.ndarray:
    dx, dy, s = hypothesis_arrays()
    narrow = np.exp(-(dx**2 + dy**2) / (2.0 * OFFSET_PRIOR_SD**2))
    w = (1.0 - OFFSET_BROAD) * narrow / narrow.sum() + OFFSET_BROAD / len(narrow)
    w = w * np.asarray(SPREAD_PRIOR)[np.searchsorted(np.asarray(SPREADS), s)]
    out: np.ndarray = w / w.sum()
    return out


class ProfileError(ValueError):
    """A profile that cannot be used; the message names the field."""


@dataclass(frozen=True)
class PersonProfile:
    person: str  # the person's id from `trial/control` ("" : unknown, nothing is kept)
    weights: np.ndarray  # (K,) over `hypothesis_arrays()`, summing to 1
    answer_errors: tuple[float, float]  # Beta pseudo-counts (wrong, right) of yes/no answers
    ref_errors: tuple[float, float]  # Beta pseudo-counts (false, true) of references
    answers: tuple[float, float]  # Beta pseudo-counts (answered, unanswered) of hovers
    trials: int = 0  # trials learned from

    @classmethod
    def neutral(cls, person: str = "") -> PersonProfile:
        return cls(person, neutral_weights(), ANSWER_ERROR_PRIOR, REF_ERROR_PRIOR, ANSWER_PRIOR, 0)

    # --- the estimates the planner uses ---

    @property
    def answer_error(self) -> float:
        """ε_a: the posterior mean of the answer error rate, within ERROR_BOUNDS."""
        return _bounded(self.answer_errors, ERROR_BOUNDS)

    @property
    def ref_error(self) -> float:
        """ε_r: the posterior mean of the reference error rate, within ERROR_BOUNDS."""
        return _bounded(self.ref_errors, ERROR_BOUNDS)

    @property
    def answer_rate(self) -> float:
        return _bounded(self.answers, ANSWER_BOUNDS)

    def offset(self) -> tuple[float, float]:
        """The posterior mean pointing offset (x, y), metres."""
        dx, dy, _ = hypothesis_arrays()
        return float(self.weights @ dx), float(self.weights @ dy)

    def sure_offset(self, z: float = SURE_Z) -> tuple[float, float]:
        """The mean offset on each axis where it is at least `z` posterior standard deviations
        from none, else no offset on that axis."""
        dx, dy, _ = hypothesis_arrays()
        out = []
        for d in (dx, dy):
            mean = float(self.weights @ d)
            sd = math.sqrt(max(0.0, float(self.weights @ d**2) - mean**2))
            out.append(mean if abs(mean) >= z * sd else 0.0)
        return out[0], out[1]

    def spread(self) -> float:
        """The posterior median of the pointing spread, metres: the hypothesis at which the
        cumulative weight passes one half (the neutral prior's: 0.12 m, the model's)."""
        cumulative = np.cumsum(self.spread_weights())
        return SPREADS[min(int(np.searchsorted(cumulative, 0.5)), len(SPREADS) - 1)]

    def spread_weights(self) -> np.ndarray:
        """(len(SPREADS),) the marginal over the spreads."""
        out: np.ndarray = self.weights.reshape(len(OFFSETS) ** 2, len(SPREADS)).sum(axis=0)
        return out

    def with_trial(self, weights: np.ndarray, answer_errors: tuple[float, float],
                   ref_errors: tuple[float, float], answers: tuple[float, float]) -> PersonProfile:
        """The profile after one more trial: `weights` is the trial's posterior over the
        hypotheses (mixed here with NEUTRAL_MIX of the neutral prior)."""
        w = (1.0 - NEUTRAL_MIX) * weights / weights.sum() + NEUTRAL_MIX * neutral_weights()
        return replace(self, weights=w, answer_errors=answer_errors, ref_errors=ref_errors,
                       answers=answers, trials=self.trials + 1)

    # --- JSON ---

    def to_json(self) -> dict[str, Any]:
        return {
            "version": VERSION,
            "person": self.person,
            "trials": self.trials,
            "offsets": list(OFFSETS),
            "spreads": list(SPREADS),
            "weights": [float(v) for v in self.weights],
            "answer_errors": list(self.answer_errors),
            "ref_errors": list(self.ref_errors),
            "answers": list(self.answers),
            # For a person reading the file; recomputed from the above when loaded.
            "estimates": {"offset_m": list(self.offset()), "spread_m": self.spread(),
                          "answer_error": self.answer_error, "ref_error": self.ref_error,
                          "answer_rate": self.answer_rate},
        }

    @classmethod
    def from_json(cls, m: Any) -> PersonProfile:
        """Validate a profile; ProfileError names the field and what was expected."""
        if not isinstance(m, dict):
            raise ProfileError(f"expected a JSON object, got {type(m).__name__}")
        if m.get("version") != VERSION:
            raise ProfileError(f"version: expected {VERSION}, got {m.get('version')!r}")
        person = m.get("person")
        if not isinstance(person, str):
            raise ProfileError(f"person: expected a string, got {person!r}")
        trials = m.get("trials")
        if not isinstance(trials, int) or isinstance(trials, bool) or trials < 0:
            raise ProfileError(f"trials: expected a count >= 0, got {trials!r}")
        for key, want in (("offsets", OFFSETS), ("spreads", SPREADS)):
            got = m.get(key)
            if not isinstance(got, list) or len(got) != len(want) or not all(
                    _number(v) and abs(v - w) < 1e-9 for v, w in zip(got, want, strict=True)):
                raise ProfileError(f"{key}: expected the hypotheses {list(want)}, got {got!r}")
        k = len(OFFSETS) ** 2 * len(SPREADS)
        weights = m.get("weights")
        if (not isinstance(weights, list) or len(weights) != k
                or not all(_number(v) and v >= 0 for v in weights) or not sum(weights) > 0):
            raise ProfileError(f"weights: expected {k} non-negative numbers, not all zero")
        w = np.asarray(weights, dtype=float)
        return cls(person, w / w.sum(), _counts(m, "answer_errors"), _counts(m, "ref_errors"),
                   _counts(m, "answers"), trials)


def _bounded(counts: tuple[float, float], bounds: tuple[float, float]) -> float:
    a, b = counts
    return min(bounds[1], max(bounds[0], a / (a + b)))


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _counts(m: dict[str, Any], key: str) -> tuple[float, float]:
    v = m.get(key)
    if (not isinstance(v, list) or len(v) != 2 or not all(_number(c) and c >= 0 for c in v)
            or not v[0] + v[1] > 0):
        raise ProfileError(f"{key}: expected two non-negative counts [a, b], not both 0, got {v!r}")
    return (float(v[0]), float(v[1]))


class SaveError(Exception):
    """A profile could not be written; the message names the path and the cause."""


class ProfileStore:
    """One JSON file per person under `folder` (the planner's state folder + `people/`),
    named by a hash of the id (any string is a valid id; the file repeats it)."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder

    def path(self, person: str) -> Path:
        digest = hashlib.sha256(person.encode("utf-8")).hexdigest()[:20]
        return self.folder / f"person-{digest}.json"

    def load(self, person: str) -> tuple[PersonProfile, str | None]:
        """The person's profile, and None; or the neutral prior and why (no file is not a
        problem: a new person). The unknown person "" always gets the neutral prior."""
        if not person:
            return PersonProfile.neutral(), None
        path = self.path(person)
        try:
            text = path.read_text()
        except FileNotFoundError:
            return PersonProfile.neutral(person), None
        except OSError as e:
            return PersonProfile.neutral(person), f"cannot read {path}: {e.strerror or e}"
        try:
            profile = PersonProfile.from_json(json.loads(text))
        except ValueError as e:  # ProfileError, or not JSON
            return PersonProfile.neutral(person), f"{path}: {e}"
        if profile.person != person:
            return PersonProfile.neutral(person), (
                f"{path}: person: holds {profile.person!r}, not {person!r}")
        return profile, None

    def save(self, profile: PersonProfile) -> None:
        """Replace the person's file atomically (temporary file, fsync, rename); SaveError if
        the disk refuses, leaving the previous file and no temporary one."""
        path = self.path(profile.person)
        tmp = path.with_name(path.name + ".tmp")
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            with open(tmp, "w") as f:
                json.dump(profile.to_json(), f, indent=1)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except OSError as e:
            with contextlib.suppress(OSError):
                os.remove(tmp)
            raise SaveError(f"cannot save the profile of {profile.person!r} at {path}: "
                            f"{e.strerror or e}") from None
