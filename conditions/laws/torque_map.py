"""The torque map of Oh et al. (paper eqs. 3-4): an angle term times a speed term.

    y_SW(theta) = K_alpha * sign(theta) * sqrt(|theta|)      for |theta| >= theta_lin
                = K_alpha * theta / sqrt(theta_lin)           inside (finite centre slope)
    y_V(x)      = -K_beta * x^2 * (x/3 - Vmax/2) + T_in,   x = speed [km/h] clipped to [0, Vmax]
    tau         = -y_SW(theta) * y_V(x)   (+ walls if enabled; the paper's map has none)
The paper does not say how the terms combine; the product makes y_V a speed-dependent gain
(heavier at speed, y_V(Vmax) = K_beta*Vmax^3/6 + T_in), which is the map's stated purpose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from conditions.fields import check_fields, flag, num
from conditions.laws.base import LawBase


@dataclass(frozen=True, slots=True)
class TorqueMapParams:
    PATH: ClassVar[str] = "conditions.torque_map"

    k_alpha: float = num(3.0, ge=0, unit="N m/rad^0.5", source="assumed: comparable to the current-based law at 60 km/h")
    k_beta: float = num(2.43e-6, ge=0, unit="(km/h)^-3", source="assumed: y_V(120 km/h) = 1")
    vmax_kmh: float = num(120.0, gt=0, unit="km/h", source="assumed")
    t_in: float = num(0.3, ge=0, unit="1", source="assumed: gain at standstill")
    linear_angle: float = num(math.radians(2.0), gt=0, unit="rad", source="interpretation: finite slope at centre")
    walls: bool = flag(False, source="paper Fig. 19: no hard-contact feel")

    def __post_init__(self) -> None:
        check_fields(self)


class TorqueMapLaw(LawBase):
    """Angle-and-speed torque map."""

    __slots__ = ("_ka", "_lin", "_lin_slope", "_kb", "_vmax", "_tin")
    id = "torque_map"
    Params = TorqueMapParams

    def __init__(self, params: TorqueMapParams | None = None, walls=None) -> None:
        super().__init__(params, walls)
        p = self.params
        self._ka, self._lin = p.k_alpha, p.linear_angle
        self._lin_slope = p.k_alpha / math.sqrt(p.linear_angle)
        self._kb, self._vmax, self._tin = p.k_beta, p.vmax_kmh, p.t_in

    def speed_gain(self, speed: float) -> float:
        """y_V of eq. (4) at speed [m/s]."""
        x = speed * 3.6
        x = 0.0 if x < 0.0 else (self._vmax if x > self._vmax else x)
        return -self._kb * x * x * (x / 3.0 - self._vmax / 2.0) + self._tin

    def _torque(self, theta: float, omega: float, current: float, speed: float) -> float:
        a = abs(theta)
        y_sw = self._lin_slope * theta if a < self._lin else math.copysign(self._ka * math.sqrt(a), theta)
        tau = -y_sw * self.speed_gain(speed)
        return tau + self._wall(theta, omega) if self.walls is not None else tau
