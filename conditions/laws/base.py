"""What a feel law sees and returns. A law is a pure function of this input: no state, no clock."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol


@dataclass(frozen=True, slots=True)
class LawInput:
    """One tick's measurements, SI units, positive counter-clockwise."""

    theta: float  # handwheel angle [rad]
    omega: float  # handwheel angular velocity [rad/s]
    current: float  # measured roadwheel motor current [A] (the current-based law's signal)
    speed: float  # vehicle speed [m/s]


class FeelLaw(Protocol):
    """A force-feedback condition: the handwheel motor torque [N*m] for one tick's input."""

    id: str

    def torque(self, x: LawInput) -> float: ...
