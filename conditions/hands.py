"""Hands the closed loop knows beyond a plain callable: a holding (spring-damper) hand and a tabulated one.

Both are objects the compiled kernel can run as well as the Python path: a `HoldingHand`'s torque
is the scalar function `holding_hand_torque` (one definition for both paths), and any hand with a
`sample(t)` method depends on time only and is tabulated once for the whole run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from conditions.errors import ParameterError
from conditions.scalar import constants, scalar


@scalar(inputs=3)
def holding_hand_torque(t: float, theta: float, omega: float,
                        angle: float, stiffness: float, damping: float, until: float) -> float:
    """stiffness*(angle - theta) - damping*omega while t < until, else 0 [N m] (a hold, then a release)."""
    return stiffness * (angle - theta) - damping * omega if t < until else 0.0


@dataclass(frozen=True)
class HoldingHand:
    """A hand holding the wheel at `angle` [rad] as a spring-damper until time `until` [s], then off.

    tau_hand = stiffness*(angle - theta) - damping*omega while t < until, else 0 (a release test).
    """

    angle: float
    stiffness: float
    damping: float = 0.0
    until: float = math.inf

    def __post_init__(self) -> None:
        for name in ("angle", "stiffness", "damping"):
            if not math.isfinite(getattr(self, name)):
                raise ParameterError(f"a holding hand needs a finite {name}, got {getattr(self, name)}")
        if self.stiffness < 0 or self.damping < 0 or math.isnan(self.until):
            raise ParameterError("a holding hand needs a stiffness and a damping >= 0 and a release time")

    def __call__(self, t: float, theta: float, omega: float) -> float:
        return holding_hand_torque(t, theta, omega, *constants(holding_hand_torque, self))


@dataclass(frozen=True)
class TabulatedHand:
    """A hand torque [N m] that depends on time only: linear between (times, torques), held outside."""

    times: tuple[float, ...]
    torques: tuple[float, ...]

    def __post_init__(self) -> None:
        t = np.asarray(self.times, dtype=float)
        tau = np.asarray(self.torques, dtype=float)
        if t.ndim != 1 or t.shape != tau.shape or len(t) == 0:
            raise ParameterError("a tabulated hand needs as many torques as times, at least one")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(tau)) and np.all(np.diff(t) > 0)):
            raise ParameterError("a tabulated hand needs finite torques at finite, increasing times")
        object.__setattr__(self, "times", tuple(t.tolist()))
        object.__setattr__(self, "torques", tuple(tau.tolist()))

    def sample(self, t: np.ndarray) -> np.ndarray:
        """The torque at each time of t (the closed loop tabulates the whole run once)."""
        return np.interp(np.asarray(t, dtype=float), self.times, self.torques)

    def __call__(self, t: float, theta: float, omega: float) -> float:
        return float(self.sample(np.asarray([t]))[0])
