"""The spring model: the first condition of the paper's experiment, a centring spring (and damper).

    tau = -k*theta - c*omega (+ walls if enabled; the paper's spring condition has none)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from conditions.fields import check_fields, flag, num
from conditions.laws.base import LawBase


@dataclass(frozen=True, slots=True)
class SpringParams:
    PATH: ClassVar[str] = "conditions.spring"

    stiffness: float = num(3.0, ge=0, unit="N m/rad", source="assumed: about the current-based law's gradient")
    damping: float = num(0.0, ge=0, unit="N m s/rad", source="assumed: a plain spring")
    walls: bool = flag(False, source="paper Fig. 19: no hard-contact feel")

    def __post_init__(self) -> None:
        check_fields(self)


class SpringLaw(LawBase):
    """A linear centring spring."""

    __slots__ = ("_k", "_c")
    id = "spring"
    Params = SpringParams

    def __init__(self, params: SpringParams | None = None, walls=None) -> None:
        super().__init__(params, walls)
        self._k, self._c = self.params.stiffness, self.params.damping

    def _torque(self, theta: float, omega: float, current: float, speed: float) -> float:
        tau = -self._k * theta - self._c * omega
        return tau + self._wall(theta, omega) if self.walls is not None else tau
