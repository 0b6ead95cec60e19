"""A belief as the display reads it: checked probabilities and the heat per cell (entropy
and the confusion degree are in `placemate.runtime.belief`).

Heat is measured against the uniform prior: heat = log(n p) / log(n), clipped to
0..1, so a cell no more likely than under the uniform belief is cold, a certain cell
is hot, and a uniform belief is one colour.
"""

from __future__ import annotations

import math

import numpy as np

from placemate.runtime.messages import Belief


def heat(probs: np.ndarray) -> np.ndarray:
    """Heat 0..1 per cell: log(n p) / log(n), clipped; a single cell is hot."""
    n = probs.size
    if n == 1:
        return np.ones_like(probs, dtype=np.float32)
    with np.errstate(divide="ignore"):
        h = np.log(np.maximum(probs, 0.0) * n) / math.log(n)
    out: np.ndarray = np.clip(h, 0.0, 1.0).astype(np.float32)
    return out


class BeliefError(ValueError):
    """A belief whose probabilities cannot be shown (NaN, negative, zero sum)."""


def belief_array(msg: Belief) -> np.ndarray:
    """The belief's probabilities as a (Gx, Gy) float32 array, checked and normalised."""
    probs = np.frombuffer(msg.probs, dtype="<f4").reshape(msg.shape)
    if not np.all(np.isfinite(probs)):
        raise BeliefError("probs: contains NaN or infinite values")
    if np.any(probs < 0):
        raise BeliefError("probs: contains negative values")
    total = float(probs.sum(dtype=np.float64))
    if total <= 0:
        raise BeliefError("probs: sums to zero")
    if abs(total - 1.0) > 1e-3:
        raise BeliefError(f"probs: sums to {total:.6f}, not 1")
    out: np.ndarray = (probs / total).astype(np.float32)
    return out
