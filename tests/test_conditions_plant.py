"""The simulated plant against analytic solutions: free decay, PD steady error, eq. (5), tyres."""

import dataclasses
import math

import numpy as np
import pytest

from conditions.closed_loop import simulate
from conditions.handwheel import HandwheelParams
from conditions.laws import make_law
from conditions.params import MotorParams, PlantParams, RoadwheelParams, SensorParams, VehicleParams
from conditions.roadwheel import RoadwheelPlant
from conditions.tyre import brush_force_and_trail
from conditions.vehicle import G

FRICTIONLESS_HW = HandwheelParams(coulomb=0.0, stiction=0.0)
FRICTIONLESS_RW = RoadwheelParams(coulomb=0.0, stiction=0.0)
IDEAL_SENSOR = SensorParams(enabled=False)


@pytest.mark.parametrize("k", [3.0, 20.0])
def test_spring_free_decay_matches_closed_form(k):
    """Spring law, friction off, released from 0.5 rad: J th'' + b th' + k th = 0."""
    p = PlantParams(handwheel=FRICTIONLESS_HW)
    theta0 = 0.5
    r = simulate(make_law("spring", {"stiffness": k}), p, duration=3.0, theta0=theta0)
    J, b = p.handwheel.inertia, p.handwheel.damping
    wn = math.sqrt(k / J)
    z = b / (2 * math.sqrt(k * J))
    assert z < 1  # underdamped: a real oscillation to compare
    wd = wn * math.sqrt(1 - z * z)
    exact = theta0 * np.exp(-z * wn * r.t) * (np.cos(wd * r.t) + z * wn / wd * np.sin(wd * r.t))
    # first-order scheme: global error of order theta0 * wn * dt / 2
    assert np.max(np.abs(r.theta - exact)) < theta0 * wn * p.dt / 2
    assert r.theta.min() < -0.01 if z < 0.5 else True  # the stiff case really oscillates


def _hold(plant: RoadwheelPlant, theta_hw: float, seconds: float):
    out = None
    for _ in range(int(seconds / plant.dt)):
        out = plant.step(theta_hw, 0.0)
    return out


@pytest.mark.parametrize("load", [0.5, 2.0, -1.5])
def test_pd_steady_error_under_constant_load(load):
    """Kp*e = load at rest (Kd acts on the rate only): e_ss = load / Kp."""
    p = PlantParams(roadwheel=FRICTIONLESS_RW, sensor=IDEAL_SENSOR, vehicle=VehicleParams(tyre_contact=False))
    plant = RoadwheelPlant(p)
    plant.external_torque = load
    out = _hold(plant, 0.4, 5.0)
    e = 0.4 - out.theta_rw * p.roadwheel.steering_ratio
    assert e == pytest.approx(load / p.roadwheel.kp, rel=1e-6)


def test_pd_saturates_at_the_actuator_limit():
    p = PlantParams(roadwheel=dataclasses.replace(FRICTIONLESS_RW, torque_limit=1.0))
    plant = RoadwheelPlant(p)
    plant.external_torque = 5.0  # more than the actuator can hold
    out = plant.step(0.0, 0.0)
    for _ in range(200):
        out = plant.step(0.0, 0.0)
        assert abs(out.tau_rw_motor) <= 1.0
    assert out.tau_rw_motor == 1.0


@pytest.mark.parametrize("kt_at_motor", [False, True])
def test_current_is_torque_over_kt_eta(kt_at_motor):
    motor = MotorParams(kt=0.581, efficiency=0.85, gear=111.0, kt_at_motor=kt_at_motor)
    p = PlantParams(motor=motor, sensor=IDEAL_SENSOR)
    plant = RoadwheelPlant(p)
    kt = 0.581 * (111.0 if kt_at_motor else 1.0)
    for k in range(500):
        out = plant.step(0.5 * math.sin(k * 0.01), 0.5 * math.cos(k * 0.01))
        assert out.current == pytest.approx(out.tau_rw_motor / (kt * 0.85), rel=1e-12, abs=1e-15)
        assert out.current_measured == out.current  # disabled sensor passes it through


def test_sensor_quantises_offsets_and_is_seeded():
    sensor = SensorParams(noise_a=0.0, offset_a=0.1, resolution_a=0.05, cutoff_hz=0.0)
    plant = RoadwheelPlant(PlantParams(sensor=sensor))
    out = _hold(plant, 0.3, 1.0)
    assert out.current_measured == pytest.approx(round((out.current + 0.1) / 0.05) * 0.05, abs=1e-12)
    noisy = [RoadwheelPlant(PlantParams(sensor=SensorParams(seed=s))) for s in (1, 1, 2)]
    readings = [[pl.step(0.2, 0.0).current_measured for _ in range(300)] for pl in noisy]
    assert readings[0] == readings[1] and readings[0] != readings[2]


def test_brush_tyre_small_slip_and_saturation():
    c, mu_fz = 100e3, 7000.0
    f, trail = brush_force_and_trail(1e-4, c, mu_fz)
    assert f == pytest.approx(c * math.tan(1e-4), rel=1e-3) and trail == pytest.approx(1.0, abs=1e-3)
    f, trail = brush_force_and_trail(-0.5, c, mu_fz)
    assert f == -mu_fz and trail == 0.0
    forces = [brush_force_and_trail(a, c, mu_fz) for a in np.linspace(0.0, 0.2, 50)]
    assert all(f2[0] >= f1[0] and f2[1] <= f1[1] for f1, f2 in zip(forces, forces[1:]))  # saturates, trail shrinks


def test_steady_cornering_matches_the_linear_bicycle_model():
    """Small steer, frictionless roadwheel: ay = v^2 delta / (L + K v^2), tau_a = (t0+tc) m ay b/L / N."""
    v = VehicleParams()
    p = PlantParams(roadwheel=FRICTIONLESS_RW, sensor=IDEAL_SENSOR, vehicle=v)
    plant = RoadwheelPlant(p)
    out = _hold(plant, 0.05, 8.0)
    L, a, b = v.cg_to_front + v.cg_to_rear, v.cg_to_front, v.cg_to_rear
    K = v.mass / L * (b / v.cornering_front - a / v.cornering_rear)
    delta = out.theta_rw
    assert out.lateral_accel == pytest.approx(v.speed**2 * delta / (L + K * v.speed**2), rel=5e-3)
    front = v.mass * out.lateral_accel * b / L
    n = p.roadwheel.steering_ratio
    assert out.aligning_torque == pytest.approx((v.pneumatic_trail + v.caster_trail) * front / n, rel=1e-2)
    # and the PD holds that load with e = tau_a / Kp
    assert out.position_error == pytest.approx(out.aligning_torque / p.roadwheel.kp, rel=1e-3)


def test_aligning_gradient_lands_near_the_reference():
    """DESIGN: about 23 N m/g on centre, 1-2 / 2-4 / 3-6 N m at 0.1 / 0.2 / 0.3 g (unassisted)."""
    p = PlantParams(roadwheel=FRICTIONLESS_RW, sensor=IDEAL_SENSOR)
    torques = {}
    for theta in (0.02, 0.3, 0.6, 0.9):
        out = _hold(RoadwheelPlant(p), theta, 8.0)
        torques[out.lateral_accel / G] = out.aligning_torque
    (g0, t0), *rest = sorted(torques.items())
    assert 18 < t0 / g0 < 28
    for g, tau in rest:
        assert 10 * g <= tau <= 20 * g + 0.5


def test_standstill_is_well_behaved():
    p = PlantParams(vehicle=VehicleParams(speed_kmh=0.0))
    plant = RoadwheelPlant(p)
    for k in range(2000):
        out = plant.step(math.sin(k * 0.003), math.cos(k * 0.003) * 3)
        assert all(math.isfinite(x) for x in out)
    assert out.aligning_torque == 0.0 and out.lateral_accel == 0.0


def test_reset_restarts_bit_identically():
    plant = RoadwheelPlant(PlantParams())
    first = [plant.step(0.3, 0.1) for _ in range(300)]
    plant.reset()
    assert [plant.step(0.3, 0.1) for _ in range(300)] == first


@pytest.mark.parametrize("speed_kmh", [0.0, 30.0, 60.0, 120.0, 200.0])
def test_default_plant_settles_at_every_speed(speed_kmh):
    """The soft paper PD against the lagged aligning torque: no limit cycle (frictionless, the hard case)."""
    p = PlantParams(roadwheel=FRICTIONLESS_RW, sensor=IDEAL_SENSOR, vehicle=VehicleParams(speed_kmh=speed_kmh))
    plant = RoadwheelPlant(p)
    errors = [plant.step(0.2, 0.0).position_error for _ in range(8000)]
    assert np.ptp(errors[-2000:]) < 1e-4
