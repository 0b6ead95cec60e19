"""Entropy and the confusion degree of a belief, against hand computations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from placemate.runtime.belief import confusion_degree, entropy

pytestmark = pytest.mark.timeout(30)


def test_entropy_and_confusion_degree() -> None:
    uniform = np.full(6, 1 / 6)
    assert entropy(uniform) == pytest.approx(math.log(6))
    assert confusion_degree(uniform) == 119
    one_hot = np.zeros(6)
    one_hot[2] = 1.0
    assert entropy(one_hot) == 0.0 and confusion_degree(one_hot) == 0
    half = np.array([0.5, 0.5, 0, 0, 0, 0])
    assert confusion_degree(half) == round(119 * math.log(2) / math.log(6))


def test_a_belief_of_any_shape_is_normalised_over_all_its_cells() -> None:
    grid = np.full((9, 15), 2.0)  # unnormalised, two-dimensional
    assert entropy(grid) == pytest.approx(math.log(135))
    assert confusion_degree(grid) == 119
    assert confusion_degree(np.ones(1)) == 0


@pytest.mark.parametrize("probs", [np.zeros(4), np.array([np.nan, 1.0]), np.array([np.inf, 1.0])])
def test_probabilities_without_a_positive_finite_sum_are_refused(probs: np.ndarray) -> None:
    with pytest.raises(ValueError, match="probs"):
        entropy(probs)
