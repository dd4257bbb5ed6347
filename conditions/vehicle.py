"""Single-track (bicycle) vehicle at constant speed with first-order tyre relaxation.

States: lateral velocity v_y, yaw rate r, and the front and rear slip states alpha_f, alpha_r
that relax towards the kinematic slip with the relaxation length sigma:
    sigma * d(alpha_f)/dt = v*delta - (v_y + a*r) - v*alpha_f
    sigma * d(alpha_r)/dt =         - (v_y - b*r) - v*alpha_r
    m * (dv_y/dt + v*r) = F_f + F_r,   I_z * dr/dt = a*F_f - b*F_r
Written this way nothing divides by the speed: at standstill the slips stay put and the tyres
carry no new force (parking torque is not modelled). The relaxation term is implicit, the rest
semi-implicit Euler (forces from the new slips), stable at the 1 ms step at any speed.
"""

from __future__ import annotations

from conditions.params import VehicleParams
from conditions.tyre import brush_force_and_trail

G = 9.81  # gravity [m/s^2]


class SingleTrackVehicle:
    """The vehicle's lateral state; `step(delta, dt)` returns the kingpin aligning moment [N m]."""

    __slots__ = (
        "p", "speed", "vy", "r", "alpha_f", "alpha_r", "force_f", "force_r",
        "lateral_accel", "trail", "_mu_fz_f", "_mu_fz_r", "_wheelbase",
    )

    def __init__(self, p: VehicleParams) -> None:
        self.p = p
        self.speed = p.speed
        self._wheelbase = p.cg_to_front + p.cg_to_rear
        self._mu_fz_f = p.friction_mu * p.mass * G * p.cg_to_rear / self._wheelbase
        self._mu_fz_r = p.friction_mu * p.mass * G * p.cg_to_front / self._wheelbase
        self.reset()

    def reset(self) -> None:
        """Straight-ahead, no slip."""
        self.vy = self.r = self.alpha_f = self.alpha_r = 0.0
        self.force_f = self.force_r = self.lateral_accel = 0.0
        self.trail = self.p.pneumatic_trail + self.p.caster_trail

    def step(self, delta: float, dt: float) -> float:
        """Advance dt with roadwheel steer angle delta [rad]; the aligning moment at the kingpins [N m]."""
        p, v = self.p, self.speed
        a, b, sigma = p.cg_to_front, p.cg_to_rear, p.relaxation_length
        k = dt / sigma
        self.alpha_f = (self.alpha_f + k * (v * delta - self.vy - a * self.r)) / (1.0 + k * v)
        self.alpha_r = (self.alpha_r + k * (-self.vy + b * self.r)) / (1.0 + k * v)
        ff, trail_factor = brush_force_and_trail(self.alpha_f, p.cornering_front, self._mu_fz_f)
        fr, _ = brush_force_and_trail(self.alpha_r, p.cornering_rear, self._mu_fz_r)
        self.vy += dt * ((ff + fr) / p.mass - v * self.r)
        self.r += dt * (a * ff - b * fr) / p.yaw_inertia
        self.force_f, self.force_r = ff, fr
        self.lateral_accel = (ff + fr) / p.mass
        self.trail = p.pneumatic_trail * trail_factor + p.caster_trail
        return self.trail * ff
