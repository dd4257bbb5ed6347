"""The fixed-step closed loop of the simulated steer-by-wire system (handwheel, roadwheel, law).

One tick k (t = k*dt), in the order of the real control loop:
    plant.advance(theta_k, omega_k) -> measured current i_k
    tau_law_k = law(theta_k, omega_k, i_k, v)
    tau_hand_k = hand(t, theta_k, omega_k)   (or 0 hands-off, or the inverse dynamics of a motion)
    (theta, omega)_{k+1} = handwheel_step(tau_law_k + tau_hand_k)    (eq. 1)
With a prescribed motion the wheel follows it exactly and tau_hand is the torque the hand must
apply for that (what the driver feels); otherwise eq. (1) moves the wheel. Deterministic: no
clock, no global state; the same inputs give bit-identical arrays.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np

from conditions.errors import ParameterError
from conditions.handwheel import handwheel_step
from conditions.laws.base import FeelLaw, LawInput
from conditions.params import PlantParams
from conditions.roadwheel import RoadwheelPlant

Motion = Callable[[float], tuple[float, float]]
Hand = Callable[[float, float, float], float]


@dataclass(frozen=True)
class SimResult:
    """Per-tick arrays of one simulation (SI units; torques on the handwheel +CCW)."""

    t: np.ndarray  # time [s]
    theta: np.ndarray  # handwheel angle [rad]
    omega: np.ndarray  # handwheel rate [rad/s]
    tau_law: np.ndarray  # handwheel motor torque from the law [N m]
    tau_hand: np.ndarray  # hand torque on the wheel [N m] (the driver's effort)
    theta_rw: np.ndarray  # roadwheel steer angle [rad]
    omega_rw: np.ndarray  # its rate [rad/s]
    tau_rw_motor: np.ndarray  # RW actuator torque at the pinion [N m]
    aligning_torque: np.ndarray  # at the pinion [N m]
    current: np.ndarray  # RW motor current [A]
    current_measured: np.ndarray  # the sensor's reading [A]
    lateral_accel: np.ndarray  # [m/s^2]
    tracking_error: np.ndarray  # theta - N*theta_rw before each roadwheel step [rad, handwheel frame]
    steering_ratio: float
    speed: float  # vehicle speed [m/s]
    dt: float

    def to_mapping(self) -> dict[str, np.ndarray]:
        """The arrays by name (for saving or a DataFrame)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if isinstance(getattr(self, f.name), np.ndarray)}


def _motion_arrays(motion: Motion, t: np.ndarray) -> tuple[list[float], list[float]]:
    sample = getattr(motion, "sample", None)
    if sample is not None:
        theta, omega = sample(t)
        return np.asarray(theta, dtype=float).tolist(), np.asarray(omega, dtype=float).tolist()
    pairs = [motion(float(x)) for x in t]
    return [float(p[0]) for p in pairs], [float(p[1]) for p in pairs]


def simulate(
    law: FeelLaw,
    params: PlantParams,
    *,
    duration: float,
    motion: Motion | None = None,
    hand: Hand | None = None,
    theta0: float = 0.0,
    omega0: float = 0.0,
) -> SimResult:
    """Run the closed loop for `duration` seconds, driven by `motion` or by `hand` (None: hands off).

    `theta0`/`omega0` start a wheel that is not driven by a motion (a motion starts at motion(0)).
    The roadwheel and vehicle start straight ahead and at rest.
    """
    if motion is not None and hand is not None:
        raise ParameterError("give a prescribed motion or a hand torque, not both")
    if not duration > 0:
        raise ParameterError(f"duration must be > 0 s, got {duration}")
    dt = params.dt
    n = int(round(duration / dt))
    t = np.arange(n + 1) * dt
    hw = params.handwheel
    plant = RoadwheelPlant(params)
    speed = params.vehicle.speed
    fast = getattr(law, "_torque", None)
    torque = fast if fast is not None else (lambda th, om, i, v: law.torque(LawInput(th, om, i, v)))
    advance = plant.advance

    if motion is not None:
        th_path, om_path = _motion_arrays(motion, t)
        theta, omega = th_path[0], om_path[0]
    else:
        theta, omega = float(theta0), float(omega0)
    J, b, fc = hw.inertia, hw.damping, hw.coulomb

    rec = {name: [0.0] * n for name in (
        "theta", "omega", "tau_law", "tau_hand", "theta_p", "omega_p", "tau_rw", "tau_a",
        "current", "current_measured", "lateral_accel", "error")}
    r_th, r_om, r_law, r_hand = rec["theta"], rec["omega"], rec["tau_law"], rec["tau_hand"]
    r_thp, r_omp, r_trw, r_ta = rec["theta_p"], rec["omega_p"], rec["tau_rw"], rec["tau_a"]
    r_i, r_im, r_ay, r_err = rec["current"], rec["current_measured"], rec["lateral_accel"], rec["error"]
    vehicle, contact = plant.vehicle, plant.contact

    for k in range(n):
        i_meas = advance(theta, omega)
        tau = torque(theta, omega, i_meas, speed)
        tk = k * dt
        if motion is not None:
            th_next, om_next = th_path[k + 1], om_path[k + 1]
            friction = fc if om_next > 0.0 else (-fc if om_next < 0.0 else 0.0)
            tau_h = (J * (om_next - omega) + dt * (b * om_next + friction)) / dt - tau
        else:
            tau_h = hand(tk, theta, omega) if hand is not None else 0.0
            th_next, om_next = handwheel_step(hw, theta, omega, tau + tau_h, dt)
        r_th[k], r_om[k], r_law[k], r_hand[k] = theta, omega, tau, tau_h
        r_thp[k], r_omp[k], r_trw[k], r_ta[k] = plant.theta_p, plant.omega_p, plant.tau_rw, plant.tau_a
        r_i[k], r_im[k], r_err[k] = plant.current, i_meas, plant.error
        r_ay[k] = vehicle.lateral_accel if contact else 0.0
        theta, omega = th_next, om_next

    ratio = plant.ratio
    arr = {k: np.asarray(v, dtype=float) for k, v in rec.items()}
    return SimResult(
        t=t[:n], theta=arr["theta"], omega=arr["omega"], tau_law=arr["tau_law"], tau_hand=arr["tau_hand"],
        theta_rw=arr["theta_p"] / ratio, omega_rw=arr["omega_p"] / ratio, tau_rw_motor=arr["tau_rw"],
        aligning_torque=arr["tau_a"], current=arr["current"], current_measured=arr["current_measured"],
        lateral_accel=arr["lateral_accel"], tracking_error=arr["error"], steering_ratio=ratio,
        speed=speed, dt=dt,
    )
