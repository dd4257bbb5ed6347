"""Hydraulic power steering, the realistic reference of the paper's Fig. 12.

A mechanically linked column: the pinion load tau_L (the roadwheel actuator's shaft torque,
K_t*eta*i) is shared between the driver's torsion-bar torque tau_d and a valve assist
K_b(v)*tau_d*|tau_d| (the quadratic boost curve of an open-centre rotary valve):
    tau_d + K_b(v)*tau_d*|tau_d| = tau_L  =>  tau_d = sign(tau_L)*(sqrt(1 + 4*K_b*|tau_L|) - 1)/(2*K_b)
    K_b(v) = K_high + (K_park - K_high)*exp(-v/v_c)          (speed-sensitive: lighter when parking)
    tau_motor = -tau_d - F_col*sat(omega/w_s) (+ walls: the rack's end stops)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from conditions.fields import check_fields, flag, num
from conditions.laws.base import LawBase, saturated_sign
from conditions.scalar import scalar


@dataclass(frozen=True, slots=True)
class HpsParams:
    PATH: ClassVar[str] = "conditions.hps"

    kt: float = num(0.581, gt=0, unit="N m/A", source="paper (K_t)")
    efficiency: float = num(0.9, gt=0, le=1, unit="1", source="as plant.motor.efficiency")
    boost_park: float = num(1.0, ge=0, unit="1/(N m)", source="assumed: boost-curve gain at standstill")
    boost_high: float = num(0.15, ge=0, unit="1/(N m)", source="assumed: at high speed")
    boost_speed_kmh: float = num(30.0, gt=0, unit="km/h", source="assumed: speed scale of the boost change")
    column_friction: float = num(0.1, ge=0, unit="N m", source="assumed: column and valve friction")
    friction_band: float = num(0.05, gt=0, unit="rad/s", source="assumed: saturated sign, stable at 1 ms")
    walls: bool = flag(True, source="a mechanical rack has end stops")

    def __post_init__(self) -> None:
        check_fields(self)


@scalar(inputs=1)
def boost(speed: float, boost_park: float, boost_high: float, boost_speed_kmh: float) -> float:
    """K_b(v) [1/(N m)] at speed [m/s]."""
    return boost_high + (boost_park - boost_high) * math.exp(-speed * 3.6 / boost_speed_kmh)


@scalar(inputs=2)
def driver_torque(load: float, kb: float) -> float:
    """The torsion-bar torque [N m] that, with the valve's assist K_b*tau_d*|tau_d|, balances the load [N m]."""
    if kb <= 0.0:
        return load
    return math.copysign((math.sqrt(1.0 + 4.0 * kb * abs(load)) - 1.0) / (2.0 * kb), load)


@scalar(inputs=4)
def hps_torque(theta: float, omega: float, current: float, speed: float,
               kt: float, efficiency: float, boost_park: float, boost_high: float, boost_speed_kmh: float,
               column_friction: float, friction_band: float) -> float:
    """-tau_d(K_t*eta*i) - F_col*sgn_s(omega) [N m]."""
    kb = boost(speed, boost_park, boost_high, boost_speed_kmh)
    return -driver_torque(kt * efficiency * current, kb) - column_friction * saturated_sign(omega, friction_band)


class HpsLaw(LawBase):
    """The driver's torque of a hydraulically assisted, mechanically linked column."""

    __slots__ = ()
    id = "hps"
    Params = HpsParams
    torque_fn = staticmethod(hps_torque)

    def boost(self, speed: float) -> float:
        """K_b(v) [1/(N m)] at speed [m/s]."""
        p = self.params
        return boost(speed, p.boost_park, p.boost_high, p.boost_speed_kmh)

    def driver_torque(self, load: float, speed: float) -> float:
        """The torsion-bar torque [N m] that, with the assist, balances the pinion load [N m]."""
        return driver_torque(load, self.boost(speed))
