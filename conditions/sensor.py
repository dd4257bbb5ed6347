"""The roadwheel-motor current sensor: offset, white noise, first-order low-pass, range, ADC steps.

    measured = q(clip(lowpass(i + offset + noise), +-range)),   q(x) = resolution * round(x / resolution)
The noise is drawn in blocks from a numpy Generator seeded from the parameters, so a run is
reproducible and the per-tick cost is one list lookup.
"""

from __future__ import annotations

import math

import numpy as np

from conditions.params import SensorParams

_BLOCK = 4096


class CurrentSensor:
    """A stateful sensor sampled once per tick; `reset()` restarts its filter and noise stream."""

    __slots__ = ("p", "_alpha", "_y", "_rng", "_noise", "_k", "_on", "_offset", "_noisy", "_range", "_res")

    def __init__(self, p: SensorParams, dt: float) -> None:
        self.p = p
        self._alpha = 1.0 - math.exp(-2.0 * math.pi * p.cutoff_hz * dt) if p.cutoff_hz > 0 else 1.0
        self._on, self._offset, self._noisy = p.enabled, p.offset_a, p.noise_a > 0.0
        self._range, self._res = p.range_a, p.resolution_a
        self.reset()

    def reset(self) -> None:
        """Filter at zero, noise stream back to its start."""
        self._y = 0.0
        self._rng = np.random.default_rng(self.p.seed)
        self._noise: list[float] = []
        self._k = 0

    def measure(self, current: float) -> float:
        """One sample of the sensor for the true current [A]."""
        if not self._on:
            return current
        x = current + self._offset
        if self._noisy:
            k = self._k
            if k >= len(self._noise):
                self._noise = (self.p.noise_a * self._rng.standard_normal(_BLOCK)).tolist()
                k = 0
            x += self._noise[k]
            self._k = k + 1
        self._y += self._alpha * (x - self._y)
        y, lim = self._y, self._range
        y = lim if y > lim else (-lim if y < -lim else y)
        res = self._res
        return res * round(y / res) if res > 0.0 else y
