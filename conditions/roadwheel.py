"""The simulated roadwheel side of the steer-by-wire system, referred to the pinion.

Per tick (dt): the single-track vehicle gives the aligning moment for the current steer angle;
the PD controller drives the roadwheel towards the handwheel angle (saturated at the actuator
limit); eq. (2) advances the roadwheel with stick/slip friction; eq. (5) gives the motor current,
which the current-sensor model samples:
    tau_RW = sat(Kp*(theta_hw - theta_p) + Kd*(omega_hw - omega_p), +-tau_max)
    J_r*dw_p/dt = tau_RW - b_r*w_p - tau_fr - tau_a - tau_ext,   tau_a = (t_p + t_c)*F_yf / N
    i = tau_RW / (Kt_out * eta)
theta_p = N * delta is the roadwheel angle referred to the pinion; `theta_rw` reports delta.
"""

from __future__ import annotations

from typing import NamedTuple

from conditions.handwheel import stick_slip_step
from conditions.params import PlantParams
from conditions.scalar import bind, scalar
from conditions.sensor import CurrentSensor
from conditions.vehicle import SingleTrackVehicle


@scalar(inputs=6)
def roadwheel_step(
    theta_hw: float, omega_hw: float, theta_p: float, omega_p: float, load: float, dt: float,
    kp: float, kd: float, derivative_on_error: bool, torque_limit: float, inertia: float, damping: float,
    coulomb: float, stiction: float, kt_output: float, efficiency: float,
) -> tuple[float, float, float, float, float]:
    """The PD position controller, eq. (2) for one dt under `load` (aligning plus external torque), eq. (5).

    Returns (theta_p, omega_p, tau_RW, error, current): the error theta_hw - theta_p before the step,
    the current i = tau_RW / (K_t,out * eta) that eq. (5) gives for the actuator torque.
    """
    err = theta_hw - theta_p
    tau = kp * err + kd * ((omega_hw - omega_p) if derivative_on_error else -omega_p)
    if tau > torque_limit:
        tau = torque_limit
    elif tau < -torque_limit:
        tau = -torque_limit
    theta_p, omega_p = stick_slip_step(theta_p, omega_p, tau - load, dt, inertia, damping, coulomb, stiction)
    return theta_p, omega_p, tau, err, tau * (1.0 / (kt_output * efficiency))


class RoadwheelOutput(NamedTuple):
    """One tick of the roadwheel side (SI units, +CCW; torques referred to the pinion).

    An immutable record made every control tick: a named tuple is built in a fraction of a frozen
    dataclass's time (which sets each field through object.__setattr__).
    """

    theta_rw: float  # roadwheel steer angle delta [rad]
    omega_rw: float  # its rate [rad/s]
    tau_rw_motor: float  # RW actuator torque [N m at the pinion]
    aligning_torque: float  # tyre aligning torque [N m at the pinion]
    current: float  # RW motor current, eq. (5) [A]
    current_measured: float  # the current sensor's reading [A]
    lateral_accel: float  # vehicle lateral acceleration [m/s^2]
    yaw_rate: float  # [rad/s]
    position_error: float  # theta_hw - N*delta before the step [rad, handwheel frame]


class RoadwheelPlant:
    """Roadwheel, PD position controller, vehicle and tyres, RW motor current and its sensor."""

    __slots__ = (
        "params", "dt", "ratio", "contact", "vehicle", "sensor", "theta_p", "omega_p", "tau_rw", "tau_a",
        "current", "current_measured", "error", "external_torque", "_rw",
    )

    def __init__(self, params: PlantParams) -> None:
        self.params = params
        self.dt = params.dt
        self.ratio = params.roadwheel.steering_ratio
        self.contact = params.vehicle.tyre_contact
        self._rw = bind(roadwheel_step, params.roadwheel, params.motor)
        self.vehicle = SingleTrackVehicle(params.vehicle)
        self.sensor = CurrentSensor(params.sensor, params.dt)
        self.external_torque = 0.0  # an extra load on the roadwheel [N m at the pinion], e.g. a rack-force test
        self.reset()

    def reset(self) -> None:
        """Roadwheel straight ahead and at rest, vehicle going straight, sensor restarted."""
        self.theta_p = self.omega_p = 0.0
        self.tau_rw = self.tau_a = self.current = self.current_measured = self.error = 0.0
        self.vehicle.reset()
        self.sensor.reset()

    def advance(self, theta_hw: float, omega_hw: float) -> float:
        """Advance one dt following the handwheel; returns the measured current [A] (fast path)."""
        dt = self.dt
        if self.contact:  # the vehicle and tyres at the roadwheel's steer angle: the aligning moment
            v = self.vehicle
            v.vy, v.r, v.alpha_f, v.alpha_r, v.force_f, v.force_r, v.lateral_accel, v.trail, v.moment = v.step_fn(
                v.vy, v.r, v.alpha_f, v.alpha_r, self.theta_p / self.ratio, dt)
            tau_a = v.moment / self.ratio
        else:
            tau_a = 0.0
        self.theta_p, self.omega_p, self.tau_rw, self.error, current = self._rw(
            theta_hw, omega_hw, self.theta_p, self.omega_p, tau_a + self.external_torque, dt)
        self.tau_a, self.current = tau_a, current
        s = self.sensor
        s.y, measured = s.sample_fn(s.y, current, next(s.noise))
        self.current_measured = measured
        return measured

    def output(self) -> RoadwheelOutput:
        """The state after the last step as a RoadwheelOutput."""
        v, n = self.vehicle, self.ratio
        return RoadwheelOutput(
            self.theta_p / n, self.omega_p / n, self.tau_rw, self.tau_a, self.current,
            self.current_measured, v.lateral_accel if self.contact else 0.0, v.r if self.contact else 0.0,
            self.error,
        )

    def step(self, theta_hw: float, omega_hw: float) -> RoadwheelOutput:
        """Advance one dt following the handwheel (theta_hw [rad], omega_hw [rad/s])."""
        self.advance(theta_hw, omega_hw)
        return self.output()
