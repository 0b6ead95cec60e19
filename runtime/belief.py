"""Measures of a belief over the table's cells: its entropy and the face's confusion degree.

The planner publishes both with every belief; the face shows the degree (eq. 16 of the
thesis: round(119 H(b) / log n), 119 for a uniform belief, 0 for a certain one).
"""

from __future__ import annotations

import math

import numpy as np

CONFUSION_MAX = 119


def entropy(probs: np.ndarray) -> float:
    """Shannon entropy in nats (eq. 15) of a distribution of any shape, normalised first.
    Raises ValueError when the probabilities do not have a positive finite sum."""
    p = np.asarray(probs, dtype=np.float64).ravel()
    total = p.sum()
    if not (total > 0 and math.isfinite(total)):
        raise ValueError("probs: must have a positive finite sum")
    p = p[p > 0] / total
    return float(-(p * np.log(p)).sum())


def confusion_degree(probs: np.ndarray) -> int:
    """round(119 H(b) / log n) over the n cells of `probs`, 0..119."""
    n = probs.size
    if n < 2:
        return 0
    return int(max(0, min(CONFUSION_MAX, round(CONFUSION_MAX * entropy(probs) / math.log(n)))))
