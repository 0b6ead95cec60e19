"""The One Euro filter (Casiez, Roussel, Vogel, CHI 2012) on a 2-D point.

A first-order low-pass whose cutoff rises with the speed of the signal: still targets are
smoothed hard, moving ones follow with little lag. The first sample passes through as it
is, so a new gesture starts where it points, not where the last one ended.
"""

from __future__ import annotations

import math

XY = tuple[float, float]


def _alpha(cutoff_hz: float, dt: float) -> float:
    tau = 1.0 / (2.0 * math.pi * cutoff_hz)
    return 1.0 / (1.0 + tau / dt)


class OneEuro2D:
    def __init__(self, min_cutoff: float, beta: float, d_cutoff: float) -> None:
        if min_cutoff <= 0 or d_cutoff <= 0 or beta < 0:
            raise ValueError("One Euro filter: min_cutoff and d_cutoff must be > 0, beta >= 0")
        self.min_cutoff = min_cutoff
        self.beta = beta
        self.d_cutoff = d_cutoff
        self._t: float | None = None
        self._x: XY = (0.0, 0.0)
        self._dx: XY = (0.0, 0.0)

    def reset(self) -> None:
        self._t = None

    def __call__(self, t: float, p: XY) -> XY:
        if self._t is None:
            self._t, self._x, self._dx = t, p, (0.0, 0.0)
            return p
        dt = t - self._t
        if dt <= 0.0:  # a repeated or out-of-order stamp: keep the estimate
            return self._x
        self._t = t
        raw_dx = ((p[0] - self._x[0]) / dt, (p[1] - self._x[1]) / dt)
        a_d = _alpha(self.d_cutoff, dt)
        self._dx = (
            self._dx[0] + a_d * (raw_dx[0] - self._dx[0]),
            self._dx[1] + a_d * (raw_dx[1] - self._dx[1]),
        )
        speed = math.hypot(self._dx[0], self._dx[1])
        a = _alpha(self.min_cutoff + self.beta * speed, dt)
        self._x = (self._x[0] + a * (p[0] - self._x[0]), self._x[1] + a * (p[1] - self._x[1]))
        return self._x
