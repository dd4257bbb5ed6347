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

from conditions.params import G, VehicleParams  # noqa: F401 - G: the vehicle's gravity, re-exported
from conditions.scalar import bind, scalar
from conditions.tyre import brush_force_and_trail


@scalar(inputs=6)
def vehicle_step(
    vy: float, r: float, alpha_f: float, alpha_r: float, delta: float, dt: float,
    speed: float, cg_to_front: float, cg_to_rear: float, relaxation_length: float, cornering_front: float,
    cornering_rear: float, mass: float, yaw_inertia: float, pneumatic_trail: float, caster_trail: float,
    grip_front: float, grip_rear: float, kingpin_stiffness: float,
) -> tuple[float, float, float, float, float, float, float, float, float]:
    """One dt at steer angle delta: (vy, r, alpha_f, alpha_r, F_f, F_r, a_y, trail, aligning moment) after it.

    The moment at the kingpins is (t_p + t_c)*F_f plus the kingpin's weight-jacking stiffness times delta.
    """
    v, a, b = speed, cg_to_front, cg_to_rear
    k = dt / relaxation_length
    relax = 1.0 + k * v
    alpha_f = (alpha_f + k * (v * delta - vy - a * r)) / relax
    alpha_r = (alpha_r + k * (-vy + b * r)) / relax
    ff, trail_factor = brush_force_and_trail(alpha_f, cornering_front, grip_front)
    fr, _ = brush_force_and_trail(alpha_r, cornering_rear, grip_rear)
    a_y = (ff + fr) / mass
    vy_new = vy + dt * (a_y - v * r)
    r_new = r + dt * (a * ff - b * fr) / yaw_inertia
    trail = pneumatic_trail * trail_factor + caster_trail
    moment = trail * ff + kingpin_stiffness * delta if kingpin_stiffness != 0.0 else trail * ff
    return vy_new, r_new, alpha_f, alpha_r, ff, fr, a_y, trail, moment


class SingleTrackVehicle:
    """The vehicle's lateral state, after the last `vehicle_step`; `RoadwheelPlant.advance` steps it with `step_fn`.

    `step_fn` is `vehicle_step` with this vehicle's constants bound (a plain function, called
    directly from the plant's tick: one Python call per tick, not two); it takes all six inputs
    (vy, r, alpha_f, alpha_r, delta, dt), positionally.
    """

    __slots__ = ("p", "speed", "vy", "r", "alpha_f", "alpha_r", "force_f", "force_r", "lateral_accel", "trail",
                 "moment", "step_fn")

    def __init__(self, p: VehicleParams) -> None:
        self.p = p
        self.speed = p.speed
        self.step_fn = bind(vehicle_step, p)  # the step with its constants, by name, looked up once
        self.reset()

    def reset(self) -> None:
        """Straight-ahead, no slip."""
        self.vy = self.r = self.alpha_f = self.alpha_r = 0.0
        self.force_f = self.force_r = self.lateral_accel = 0.0
        self.trail = self.p.pneumatic_trail + self.p.caster_trail
        self.moment = 0.0
