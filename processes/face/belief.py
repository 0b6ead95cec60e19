"""Measures of a belief for the display: heat per cell, entropy, confusion degree.

Heat is measured against the uniform prior: heat = log(n p) / log(n), clipped to
0..1, so a cell no more likely than under the uniform belief is cold, a certain cell
is hot, and a uniform belief is one colour.
"""

from __future__ import annotations

import math

import numpy as np

from placemate.runtime.messages import Belief

MAX_DEGREE = 119


def heat(probs: np.ndarray) -> np.ndarray:
    """Heat 0..1 per cell: log(n p) / log(n), clipped; a single cell is hot."""
    n = probs.size
    if n == 1:
        return np.ones_like(probs, dtype=np.float32)
    with np.errstate(divide="ignore"):
        h = np.log(np.maximum(probs, 0.0) * n) / math.log(n)
    out: np.ndarray = np.clip(h, 0.0, 1.0).astype(np.float32)
    return out


def entropy(probs: np.ndarray) -> float:
    """Shannon entropy in nats of a distribution (normalised first)."""
    p = np.asarray(probs, dtype=np.float64).ravel()
    total = p.sum()
    if total <= 0 or not math.isfinite(total):
        raise ValueError("probs: must have a positive finite sum")
    p = p[p > 0] / total
    return float(-(p * np.log(p)).sum())


def confusion_degree(probs: np.ndarray) -> int:
    """round(119 H(b) / log n): 119 for a uniform belief, 0 for a certain one."""
    n = probs.size
    if n < 2:
        return 0
    return max(0, min(MAX_DEGREE, round(MAX_DEGREE * entropy(probs) / math.log(n))))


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
