"""The closed loop of `conditions.closed_loop.simulate` compiled with numba: an optional accelerator.

The same tick as the Python reference (roadwheel PD and stick/slip step, single-track vehicle
with brush tyres, current sensor, feel law, handwheel eq. 1 or a prescribed motion), written as
scalar functions on floats with the same operations in the same order (the reference's own
pure-float functions, the brush tyre and the saturated sign, are compiled as they are), so the
arrays are bit-identical to the reference: IEEE doubles, no fastmath (no FMA contraction, no
reassociation), the same libm for tan/sqrt. Parameters travel as flat float64 arrays built from the very objects
the Python path uses; the sensor noise is drawn beforehand from the sensor's own seeded generator.

numba is the one exception to the numpy-only rule of `conditions/` (docs/model.md,
"Performance"): it is imported here inside try/except, this module is imported only by
`simulate`, and without numba `simulate` runs the Python reference.
"""

from __future__ import annotations

import math

import numpy as np

from conditions.laws.current_based import CurrentBasedLaw
from conditions.laws.base import saturated_sign
from conditions.laws.hps import HpsLaw
from conditions.laws.spring import SpringLaw
from conditions.laws.torque_map import TorqueMapLaw
from conditions.params import PlantParams, SensorParams
from conditions.roadwheel import RoadwheelPlant
from conditions.sensor import _BLOCK
from conditions.tyre import brush_force_and_trail

try:  # optional: the accelerator, not a requirement of conditions/
    import numba
except ImportError:  # pragma: no cover - numba is a project dependency
    numba = None


def available() -> bool:
    """Whether numba could be imported (the compiled kernel can run)."""
    return numba is not None


def _jit(fn):
    return numba.njit(cache=True)(fn) if numba is not None else fn


# law kinds and their parameter slots (law_p[0:10]); walls in law_p[10:16]
SPRING, TORQUE_MAP, CURRENT_BASED, HPS = 0, 1, 2, 3
_LAW_KINDS = {SpringLaw: SPRING, TorqueMapLaw: TORQUE_MAP, CurrentBasedLaw: CURRENT_BASED, HpsLaw: HPS}
_WALLS = 10

# drive modes: hands off, a per-tick hand-torque table, a holding (spring-damper) hand, a motion
HANDS_OFF, HAND_TABLE, HAND_HOLD, MOTION = 0, 1, 2, 3

#: Rows of the kernel's output, in order.
ROWS = ("theta", "omega", "tau_law", "tau_hand", "theta_p", "omega_p", "tau_rw", "tau_a",
        "current", "current_measured", "lateral_accel", "error")


def law_vector(law: object, speed: float) -> tuple[int, np.ndarray] | None:
    """(kind, parameters) of a registered law for the kernel, or None for a law it does not know."""
    kind = _LAW_KINDS.get(type(law))
    if kind is None:
        return None
    p = law.params
    v = np.zeros(_WALLS + 6)
    if kind == SPRING:
        v[:2] = (p.stiffness, p.damping)
    elif kind == TORQUE_MAP:
        # the speed term is constant over a run: the law's own method, evaluated once
        v[:4] = (p.k_alpha / math.sqrt(p.linear_angle), p.linear_angle, p.k_alpha, law.speed_gain(speed))
    elif kind == CURRENT_BASED:
        v[:7] = (p.g_feel, p.kt, p.ka, p.kv, p.kfc, p.friction_band, 1.0 if p.assist else 0.0)
    else:
        v[:4] = (p.kt * p.efficiency, law.boost(speed), p.column_friction, p.friction_band)
    w = law.walls
    if w is not None:
        v[_WALLS:] = (1.0, w.lock_angle, w.k_lock, w.damping, w.cutoff_margin, w.damping_ramp)
    return kind, v


def plant_vector(params: PlantParams) -> np.ndarray:
    """Every plant constant of a tick, taken from the objects the Python reference steps."""
    plant = RoadwheelPlant(params)
    hw, rw, veh, sen = params.handwheel, plant.rw, plant.vehicle, plant.sensor
    a, b, sigma, c_f, c_r, mass, yaw_inertia, t0, tc = veh._c
    return np.array([
        params.dt, hw.inertia, hw.damping, hw.coulomb, hw.stiction,  # 0-4
        rw.inertia, rw.damping, rw.coulomb, rw.stiction,  # 5-8
        plant.kp, plant.kd, plant.ratio, plant.tau_max, plant.inv_kt_eta, plant.external_torque,  # 9-14
        1.0 if plant.contact else 0.0, veh.speed, a, b, sigma, c_f, c_r, mass, yaw_inertia, t0, tc,  # 15-25
        veh._mu_fz_f, veh._mu_fz_r,  # 26-27
        1.0 if sen._on else 0.0, sen._offset, 1.0 if sen._noisy else 0.0, sen._alpha, sen._range, sen._res,  # 28-33
    ], dtype=float)


def sensor_noise(p: SensorParams, n: int) -> np.ndarray:
    """The first n noise samples the sensor adds, drawn in its blocks from its seeded generator."""
    if not (p.enabled and p.noise_a > 0.0):
        return np.zeros(0)
    rng = np.random.default_rng(p.seed)
    blocks = [p.noise_a * rng.standard_normal(_BLOCK) for _ in range(-(-n // _BLOCK))]
    return np.concatenate(blocks)[:n] if blocks else np.zeros(0)


# the reference's own pure-float functions, compiled as they are
_sat_sign = _jit(saturated_sign)
_brush = _jit(brush_force_and_trail)


@_jit
def _stick_slip(inertia, damping, coulomb, stiction, theta, omega, tau_ext, dt):
    momentum = inertia * omega + dt * tau_ext
    moving = omega != 0.0
    limit = (coulomb if moving else stiction) * dt
    if abs(momentum) <= limit:
        omega_new = 0.0
    else:
        friction_impulse = math.copysign(coulomb * dt, momentum)
        omega_new = (momentum - friction_impulse) / (inertia + damping * dt)
        if moving and (omega_new > 0.0) != (omega > 0.0) and abs(tau_ext) <= stiction:
            omega_new = 0.0
    return theta + dt * omega_new, omega_new


@_jit
def _wall(theta, omega, lp):
    lock = lp[_WALLS + 1]
    if -lock <= theta <= lock:
        return 0.0
    pen = abs(theta) - lock
    if pen > lp[_WALLS + 4]:
        return 0.0
    ramp = pen / lp[_WALLS + 5]
    c = lp[_WALLS + 3] * (ramp if ramp < 1.0 else 1.0)
    if theta > 0.0:
        tau = -lp[_WALLS + 2] * pen - c * omega
        return tau if tau < 0.0 else 0.0
    tau = lp[_WALLS + 2] * pen - c * omega
    return tau if tau > 0.0 else 0.0


@_jit
def _law(kind, lp, theta, omega, current, speed):
    if kind == 0:  # spring
        tau = -lp[0] * theta - lp[1] * omega
    elif kind == 1:  # torque map
        a = abs(theta)
        y_sw = lp[0] * theta if a < lp[1] else math.copysign(lp[2] * math.sqrt(a), theta)
        tau = -y_sw * lp[3]
    elif kind == 2:  # current based
        assist = 0.0
        if lp[6] != 0.0:
            assist = lp[2] * theta * abs(theta) - _sat_sign(omega, lp[5]) * lp[3] * speed * 3.6
        tau = -lp[0] * (lp[1] * current - assist) - lp[4] * theta
    else:  # hps
        load = lp[0] * current
        kb = lp[1]
        if kb <= 0.0:
            driver = load
        else:
            driver = math.copysign((math.sqrt(1.0 + 4.0 * kb * abs(load)) - 1.0) / (2.0 * kb), load)
        tau = -driver - lp[2] * _sat_sign(omega, lp[3])
    if lp[_WALLS] != 0.0:
        tau = tau + _wall(theta, omega, lp)
    return tau


@_jit
def _run(kind, lp, pp, noise, drive, th_path, om_path, hand_tab, hand_p, theta, omega, out):
    """All ticks of the closed loop into out (rows as ROWS, one column per tick)."""
    n = out.shape[1]
    dt, J, b, fc, fs = pp[0], pp[1], pp[2], pp[3], pp[4]
    rj, rb, rfc, rfs = pp[5], pp[6], pp[7], pp[8]
    kp, kd, ratio, tau_max, inv_kt_eta, ext = pp[9], pp[10], pp[11], pp[12], pp[13], pp[14]
    contact, v = pp[15] != 0.0, pp[16]
    va, vb, sigma, c_f, c_r, mass, yaw_inertia, t0, tc = pp[17], pp[18], pp[19], pp[20], pp[21], pp[22], pp[23], pp[24], pp[25]
    mu_fz_f, mu_fz_r = pp[26], pp[27]
    s_on, s_offset, s_noisy, s_alpha, s_range, s_res = pp[28] != 0.0, pp[29], pp[30] != 0.0, pp[31], pp[32], pp[33]
    theta_p = omega_p = 0.0
    vy = r = alpha_f = alpha_r = 0.0
    lateral_accel = 0.0
    y = 0.0
    for k in range(n):
        # roadwheel side: vehicle and tyres, PD, stick/slip step, current, sensor
        if contact:
            delta = theta_p / ratio
            kk = dt / sigma
            alpha_f = (alpha_f + kk * (v * delta - vy - va * r)) / (1.0 + kk * v)
            alpha_r = (alpha_r + kk * (-vy + vb * r)) / (1.0 + kk * v)
            ff, trail_factor = _brush(alpha_f, c_f, mu_fz_f)
            fr, _unused = _brush(alpha_r, c_r, mu_fz_r)
            vy_new = vy + dt * ((ff + fr) / mass - v * r)
            r = r + dt * (va * ff - vb * fr) / yaw_inertia
            vy = vy_new
            lateral_accel = (ff + fr) / mass
            tau_a = (t0 * trail_factor + tc) * ff / ratio
        else:
            tau_a = 0.0
        err = theta - theta_p
        tau_rw = kp * err + kd * (omega - omega_p)
        if tau_rw > tau_max:
            tau_rw = tau_max
        elif tau_rw < -tau_max:
            tau_rw = -tau_max
        theta_p, omega_p = _stick_slip(rj, rb, rfc, rfs, theta_p, omega_p, tau_rw - tau_a - ext, dt)
        current = tau_rw * inv_kt_eta
        if s_on:
            x = current + s_offset
            if s_noisy:
                x += noise[k]
            y += s_alpha * (x - y)
            ys = s_range if y > s_range else (-s_range if y < -s_range else y)
            # Python's round() is half-to-even and returns an int (never -0)
            i_meas = s_res * (np.rint(ys / s_res) + 0.0) if s_res > 0.0 else ys
        else:
            i_meas = current
        # the law, then the hand and the handwheel
        tau = _law(kind, lp, theta, omega, i_meas, v)
        if drive == 3:
            th_next, om_next = th_path[k + 1], om_path[k + 1]
            friction = fc if om_next > 0.0 else (-fc if om_next < 0.0 else 0.0)
            tau_h = (J * (om_next - omega) + dt * (b * om_next + friction)) / dt - tau
        else:
            if drive == 1:
                tau_h = hand_tab[k]
            elif drive == 2:
                tau_h = hand_p[0] * (hand_p[1] - theta) - hand_p[2] * omega if k * dt < hand_p[3] else 0.0
            else:
                tau_h = 0.0
            th_next, om_next = _stick_slip(J, b, fc, fs, theta, omega, tau + tau_h, dt)
        out[0, k], out[1, k], out[2, k], out[3, k] = theta, omega, tau, tau_h
        out[4, k], out[5, k], out[6, k], out[7, k] = theta_p, omega_p, tau_rw, tau_a
        out[8, k], out[9, k], out[10, k], out[11, k] = current, i_meas, lateral_accel if contact else 0.0, err
        theta, omega = th_next, om_next


_EMPTY = np.zeros(0)


def run(
    law: object,
    params: PlantParams,
    n: int,
    drive: int,
    *,
    th_path: np.ndarray = _EMPTY,
    om_path: np.ndarray = _EMPTY,
    hand_table: np.ndarray = _EMPTY,
    hand_params: np.ndarray = _EMPTY,
    theta0: float = 0.0,
    omega0: float = 0.0,
) -> dict[str, np.ndarray] | None:
    """The closed loop's n ticks as arrays by ROWS name, or None if the kernel does not know the law."""
    spec = law_vector(law, params.vehicle.speed)
    if spec is None:
        return None
    kind, lp = spec
    out = np.empty((len(ROWS), n))
    f64 = np.ascontiguousarray
    _run(kind, lp, plant_vector(params), sensor_noise(params.sensor, n), drive,
         f64(th_path, dtype=float), f64(om_path, dtype=float), f64(hand_table, dtype=float),
         f64(hand_params, dtype=float), float(theta0), float(omega0), out)
    return dict(zip(ROWS, out))
