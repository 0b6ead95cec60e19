"""Beliefs and scenes for the face's tests, and where the heat lands in a rendered image."""

from __future__ import annotations

import numpy as np

from placemate.runtime.belief import confusion_degree, entropy
from placemate.runtime.messages import Belief, Scene, SceneObject

OBJECTS = (("bowl", (0.30, 0.45)), ("fork", (0.55, 0.95)), ("spoon", (0.80, 1.45)),
           ("cup", (0.25, 1.60)))


def scene(grid: tuple[int, int] = (9, 15)) -> Scene:
    return Scene((1.135, 1.88), grid, tuple(SceneObject(n, xy) for n, xy in OBJECTS), "box")


def peaked(grid: tuple[int, int], cell: tuple[int, int], p: float = 0.6) -> np.ndarray:
    n = grid[0] * grid[1]
    probs = np.full(grid, (1.0 - p) / (n - 1), dtype=np.float64)
    probs[cell] = p
    return probs.astype(np.float32)


def belief_msg(probs: np.ndarray, trial: int = 1, step: int = 0) -> Belief:
    flat = int(np.argmax(probs))
    gy = probs.shape[1]
    return Belief(trial=trial, step=step, shape=(probs.shape[0], probs.shape[1]),
                  probs=probs.astype("<f4").tobytes(), argmax=(flat // gy, flat % gy),
                  p_max=float(probs.max()), entropy=entropy(probs), confusion=confusion_degree(probs),
                  committed=False)


def hottest_box(img: np.ndarray) -> tuple[int, int, int, int]:
    """Bounding box (x0, y0, x1, y1) of the reddest pixels: red well above green."""
    score = img[:, :, 2].astype(int) - img[:, :, 1].astype(int)
    ys, xs = np.nonzero(score >= score.max() - 10)
    return int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1


def inside(box: tuple[int, int, int, int], rect: tuple[int, int, int, int]) -> bool:
    return rect[0] <= box[0] and rect[1] <= box[1] and box[2] <= rect[2] and box[3] <= rect[3]
