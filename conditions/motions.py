"""Prescribed handwheel motions for torque-angle profiles and sweeps: (theta, omega) of time.

Each is a small callable object: `m(t) -> (theta, omega)` for one time, and `m.sample(t)` for a
numpy array of times (the closed loop precomputes the whole motion once).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from conditions.errors import ParameterError


class _Motion:
    """Scalar evaluation through the vectorised `sample`."""

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def __call__(self, t: float) -> tuple[float, float]:
        theta, omega = self.sample(np.asarray([t], dtype=float))
        return float(theta[0]), float(omega[0])


@dataclass(frozen=True)
class Sine(_Motion):
    """theta = A*sin(2*pi*f*t) [rad]."""

    amplitude: float
    frequency: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.frequency) and self.frequency > 0 and math.isfinite(self.amplitude)):
            raise ParameterError(
                f"a sine motion needs a finite amplitude and a frequency > 0 Hz, got {self.amplitude}, {self.frequency}"
            )

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w = 2.0 * math.pi * self.frequency
        return self.amplitude * np.sin(w * t), self.amplitude * w * np.cos(w * t)

    def describe(self) -> str:
        return f"sine +-{math.degrees(self.amplitude):.0f} deg at {self.frequency:g} Hz"


@dataclass(frozen=True)
class Triangle(_Motion):
    """Constant-rate sweeps between +-A [rad] at rate [rad/s], starting at 0 going positive."""

    amplitude: float
    rate: float

    def __post_init__(self) -> None:
        if not (0 < self.amplitude < math.inf and 0 < self.rate < math.inf):
            raise ParameterError("a triangle motion needs an amplitude > 0 and a rate > 0")

    @property
    def period(self) -> float:
        return 4.0 * self.amplitude / self.rate

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a, period = self.amplitude, self.period
        phase = np.mod(np.asarray(t, dtype=float) + period / 4.0, period) / period  # 0..1, 0 at -A
        rising = phase < 0.5
        theta = np.where(rising, -a + 4.0 * a * phase, 3.0 * a - 4.0 * a * phase)
        omega = np.where(rising, self.rate, -self.rate)
        return theta, omega

    def describe(self) -> str:
        return f"triangle +-{math.degrees(self.amplitude):.0f} deg at {math.degrees(self.rate):.0f} deg/s"


@dataclass(frozen=True)
class RampHold(_Motion):
    """From 0 to `target` [rad] at `rate` [rad/s], then held."""

    target: float
    rate: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.target) and math.isfinite(self.rate) and self.rate > 0):
            raise ParameterError("a ramp-and-hold motion needs a finite target and a rate > 0")

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=float)
        t_end = abs(self.target) / self.rate
        moving = t < t_end
        theta = np.where(moving, math.copysign(self.rate, self.target) * t, self.target)
        omega = np.where(moving, math.copysign(self.rate, self.target), 0.0)
        return theta, omega

    def describe(self) -> str:
        return f"ramp to {math.degrees(self.target):.0f} deg at {math.degrees(self.rate):.0f} deg/s, hold"
