"""The spring model: the first condition of the paper's experiment, a centring spring (and damper).

    tau = -k*theta - c*omega (+ walls if enabled; the paper's spring condition has none)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from conditions.fields import check_fields, flag, num
from conditions.laws.base import LawBase
from conditions.scalar import scalar


@dataclass(frozen=True, slots=True)
class SpringParams:
    PATH: ClassVar[str] = "conditions.spring"

    stiffness: float = num(3.0, ge=0, unit="N m/rad", source="assumed: about the current-based law's gradient")
    damping: float = num(0.0, ge=0, unit="N m s/rad", source="assumed: a plain spring")
    walls: bool = flag(False, source="paper Fig. 19: no hard-contact feel")

    def __post_init__(self) -> None:
        check_fields(self)


@scalar(inputs=4)
def spring_torque(theta: float, omega: float, current: float, speed: float, stiffness: float, damping: float) -> float:
    """-k*theta - c*omega [N m]."""
    return -stiffness * theta - damping * omega


class SpringLaw(LawBase):
    """A linear centring spring."""

    __slots__ = ()
    id = "spring"
    Params = SpringParams
    torque_fn = staticmethod(spring_torque)
