"""The measured-current-based law (paper eqs. 6-10), the method under study.

    tau_assist = sign(theta)*K_a*theta^2 - sat(omega/w_s)*K_v*V_v            (eq. 7, odd in theta)
    tau_motor  = -G_feel*(K_t*i - tau_assist) + T_fc + tau_ll                 (eqs. 6, 8, 9)
    T_fc       = -K_fc*theta (free_control = "stiffness", eq. 8) or -K_fc*omega ("damping",
                 the text's "additional damping")
The paper's feedback is the reaction the driver feels; the handwheel motor applies its negative
(centring torque is negative for a positive angle), so the free-control term -K_fc*theta centres.
V_v is in km/h and K_v in N m per km/h: the paper's K_v = 3 is read as 3 mN m/(km/h) (0.18 N m
of speed-scaled friction at 60 km/h; read literally, 180 N m). sat() is the saturated sign.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from conditions.fields import check_fields, choice, flag, num
from conditions.laws.base import LawBase, saturated_sign
from conditions.scalar import scalar


@dataclass(frozen=True, slots=True)
class CurrentBasedParams:
    PATH: ClassVar[str] = "conditions.current_based"

    g_feel: float = num(1.0, ge=0, unit="1", source="paper (G_feel)")
    kt: float = num(0.581, gt=0, unit="N m/A", source="paper (K_t)")
    ka: float = num(0.3, ge=0, unit="N m/rad^2", source="paper (K_a)")
    kv: float = num(0.003, ge=0, unit="N m/(km/h)", source="paper K_v = 3, read in mN m/(km/h)")
    kfc: float = num(0.02, ge=0, unit="N m/rad or N m s/rad", source="paper (K_fc)")
    free_control: str = choice("stiffness", ("stiffness", "damping"),
                               source="paper eq. (8) (stiffness); its text calls it damping")
    friction_band: float = num(0.05, gt=0, unit="rad/s", source="assumed: saturated sign, stable at 1 ms")
    assist: bool = flag(True, source="paper: off for Figs. 9-10")
    walls: bool = flag(True, source="paper eq. (9)")

    def __post_init__(self) -> None:
        check_fields(self)

    @property
    def damping_free_control(self) -> bool:
        """Whether T_fc acts on the rate (-K_fc*omega) rather than the angle (-K_fc*theta)."""
        return self.free_control == "damping"


@scalar(inputs=3)
def assist_torque(theta: float, omega: float, speed: float, ka: float, kv: float, friction_band: float) -> float:
    """tau_assist of eq. (7) [N m], with sign(theta)*theta^2 and the saturated sign of omega."""
    return ka * theta * abs(theta) - saturated_sign(omega, friction_band) * kv * speed * 3.6


@scalar(inputs=4)
def current_based_torque(theta: float, omega: float, current: float, speed: float,
                         g_feel: float, kt: float, ka: float, kv: float, kfc: float, friction_band: float,
                         assist: bool, damping_free_control: bool) -> float:
    """-G_feel*(K_t*i - tau_assist) + T_fc [N m] (eqs. 6-8, the walls apart)."""
    tau_assist = assist_torque(theta, omega, speed, ka, kv, friction_band) if assist else 0.0
    return -g_feel * (kt * current - tau_assist) - kfc * (omega if damping_free_control else theta)


class CurrentBasedLaw(LawBase):
    """Feel from the measured roadwheel-motor current, with assist, free control and walls."""

    __slots__ = ()
    id = "current_based"
    Params = CurrentBasedParams
    torque_fn = staticmethod(current_based_torque)

    def assist_torque(self, theta: float, omega: float, speed: float) -> float:
        """tau_assist of eq. (7) [N m] (0 with the assist off)."""
        p = self.params
        return assist_torque(theta, omega, speed, p.ka, p.kv, p.friction_band) if p.assist else 0.0
