"""The 1€ filter (Casiez, Roussel and Vogel, CHI 2012) over whole landmark arrays: a
low-pass whose cut-off rises with speed, so a still pose loses its jitter and a fast one
little of its lag. Causal: each output depends only on frames seen."""

from __future__ import annotations

import math

import numpy as np


def _alpha(cutoff_hz: float | np.ndarray, dt: float) -> np.ndarray:
    tau = 1.0 / (2.0 * math.pi * np.asarray(cutoff_hz))
    return 1.0 / (1.0 + tau / dt)


class OneEuroFilter:
    def __init__(self, min_cutoff_hz: float = 1.0, beta: float = 5.0,
                 derivative_cutoff_hz: float = 1.0):
        self.min_cutoff, self.beta, self.d_cutoff = min_cutoff_hz, beta, derivative_cutoff_hz
        self.value: np.ndarray | None = None
        self.speed: np.ndarray | None = None
        self.t: float | None = None

    def reset(self) -> None:
        self.value = self.speed = self.t = None

    def __call__(self, x: np.ndarray, t: float) -> np.ndarray:
        if self.value is None or self.t is None or t <= self.t:
            self.value, self.speed, self.t = x.copy(), np.zeros_like(x), t
            return x.copy()
        dt = t - self.t
        speed = (x - self.value) / dt
        a_d = _alpha(self.d_cutoff, dt)
        assert self.speed is not None
        self.speed = a_d * speed + (1 - a_d) * self.speed
        a = _alpha(self.min_cutoff + self.beta * np.abs(self.speed), dt)
        self.value = a * x + (1 - a) * self.value
        self.t = t
        return self.value.copy()
