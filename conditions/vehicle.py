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
        "lateral_accel", "trail", "_mu_fz_f", "_mu_fz_r", "_wheelbase", "_c",
    )

    def __init__(self, p: VehicleParams) -> None:
        self.p = p
        self.speed = p.speed
        # constants of the step, looked up once
        self._c = (p.cg_to_front, p.cg_to_rear, p.relaxation_length, p.cornering_front, p.cornering_rear,
                   p.mass, p.yaw_inertia, p.pneumatic_trail, p.caster_trail)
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
        a, b, sigma, c_f, c_r, mass, yaw_inertia, t0, tc = self._c
        v, vy, r = self.speed, self.vy, self.r
        k = dt / sigma
        alpha_f = self.alpha_f = (self.alpha_f + k * (v * delta - vy - a * r)) / (1.0 + k * v)
        alpha_r = self.alpha_r = (self.alpha_r + k * (-vy + b * r)) / (1.0 + k * v)
        ff, trail_factor = brush_force_and_trail(alpha_f, c_f, self._mu_fz_f)
        fr, _ = brush_force_and_trail(alpha_r, c_r, self._mu_fz_r)
        self.vy = vy + dt * ((ff + fr) / mass - v * r)
        self.r = r + dt * (a * ff - b * fr) / yaw_inertia
        self.force_f, self.force_r = ff, fr
        self.lateral_accel = (ff + fr) / mass
        trail = self.trail = t0 * trail_factor + tc
        return trail * ff
