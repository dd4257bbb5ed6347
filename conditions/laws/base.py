"""What a feel law sees and returns. A law is a pure function of this input: no state, no clock."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Protocol

from conditions.walls import WallParams, wall_torque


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


class LawBase:
    """Shared plumbing of the registered laws: parameters, walls, `torque`, `to_mapping`.

    A law implements `_torque(theta, omega, current, speed)` on plain floats (the fast path the
    closed-loop simulation calls); `torque(LawInput)` is the FeelLaw interface.
    """

    __slots__ = ("params", "walls")
    id: str = ""
    Params: type = object

    def __init__(self, params: Any = None, walls: WallParams | None = None) -> None:
        self.params = params if params is not None else self.Params()
        self.walls = (walls or WallParams()) if getattr(self.params, "walls", False) else None

    def torque(self, x: LawInput) -> float:
        """The handwheel motor torque [N m, +CCW] for one tick's input."""
        return self._torque(x.theta, x.omega, x.current, x.speed)

    def _torque(self, theta: float, omega: float, current: float, speed: float) -> float:
        raise NotImplementedError

    def _wall(self, theta: float, omega: float) -> float:
        w = self.walls
        if w is None or -w.lock_angle <= theta <= w.lock_angle:
            return 0.0
        return wall_torque(theta, omega, w)

    def to_mapping(self) -> dict[str, Any]:
        """The law's parameters as a plain dict (the `[conditions.<id>]` table)."""
        return {f.name: getattr(self.params, f.name) for f in dataclasses.fields(self.params)}

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.params!r}, walls={self.walls!r})"


def saturated_sign(omega: float, band: float) -> float:
    """sign(omega) smoothed to a line inside +-band: a Karnopp-like friction sign, chatter-free at 1 ms."""
    s = omega / band
    return 1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)
