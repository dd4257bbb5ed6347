"""The closed loop: determinism, the paper's qualitative claims as invariants, metric checks."""

import dataclasses
import math

import numpy as np
import pytest

from conditions.closed_loop import simulate
from conditions.errors import ParameterError
from conditions.handwheel import HandwheelParams
from conditions.laws import LawInput, make_law
from conditions.metrics import hysteresis_half_width, rectangularity
from conditions.motions import RampHold, Sine, Triangle
from conditions.params import PlantParams, VehicleParams

NO_CONTACT = PlantParams(vehicle=VehicleParams(tyre_contact=False))


def test_bit_identical_reruns():
    law = make_law("current_based")
    runs = [simulate(law, PlantParams(), duration=2.0, motion=Sine(1.0, 0.5)) for _ in range(2)]
    runs += [simulate(law, PlantParams(), duration=2.0, theta0=1.0) for _ in range(2)]
    for a, b in (runs[:2], runs[2:]):
        for name, x in a.to_mapping().items():
            assert np.array_equal(x, b.to_mapping()[name]), name


def test_a_prescribed_motion_is_followed_and_the_hand_torque_balances_eq_1():
    p = PlantParams()
    r = simulate(make_law("spring"), p, duration=2.0, motion=Sine(0.5, 0.5))
    assert np.allclose(r.theta, 0.5 * np.sin(math.pi * r.t))
    # eq. (1), discretised as the handwheel step: J dw = dt*(tau_law + tau_hand - b w' - fc sign w')
    hw = p.handwheel
    w1 = r.omega[1:]
    lhs = hw.inertia * np.diff(r.omega) / p.dt + hw.damping * w1 + hw.coulomb * np.sign(w1)
    assert np.allclose(lhs, r.tau_law[:-1] + r.tau_hand[:-1])


def test_the_law_sees_the_measured_current():
    r = simulate(make_law("current_based", {"assist": False, "kfc": 0.0, "walls": False}), PlantParams(),
                 duration=1.0, motion=Sine(0.5, 1.0))
    assert np.allclose(r.tau_law, -0.581 * r.current_measured)
    assert not np.array_equal(r.current, r.current_measured)  # the sensor model is on by default


def test_without_tyre_contact_the_torque_angle_loop_is_rectangular():
    """Paper Fig. 9: no aligning torque, constant-rate motion: the current carries friction and damping.

    A rectangle fills its bounding box; an axis-aligned ellipse fills pi/4 = 79 % of it.
    """
    law = make_law("current_based", {"assist": False, "kfc": 0.0, "walls": False})
    motion = Triangle(math.radians(90), math.radians(90))
    r = simulate(law, NO_CONTACT, duration=2 * motion.period, motion=motion)
    half = len(r.t) // 2  # the second cycle, past the start-up
    assert rectangularity(r.theta[half:], r.tau_law[half:]) > 0.85
    with_contact = simulate(law, PlantParams(), duration=2 * motion.period, motion=motion)
    assert rectangularity(with_contact.theta[half:], with_contact.tau_law[half:]) < 0.5


def test_hysteresis_metric_matches_the_analytic_spring_damper_loop():
    """Spring law, friction off, sine A sin(wt): hand torque zero at |theta| = A b w / |k - J w^2 + i b w|."""
    p = PlantParams(handwheel=HandwheelParams(coulomb=0.0, stiction=0.0))
    k, amplitude = 3.0, 1.0
    for f in (0.2, 1.0):
        r = simulate(make_law("spring", {"stiffness": k}), p, duration=2.0 / f, motion=Sine(amplitude, f))
        w = 2 * math.pi * f
        J, b = p.handwheel.inertia, p.handwheel.damping
        expected = amplitude * b * w / math.hypot(k - J * w * w, b * w)
        assert hysteresis_half_width(r.theta, r.tau_hand) == pytest.approx(expected, rel=0.02)


def test_hysteresis_grows_with_handwheel_frequency():
    """Paper Fig. 14: the current-based feel's loop widens with the handwheel frequency."""
    law = make_law("current_based")
    widths = []
    for f in (0.05, 0.2, 0.5, 1.0, 2.0):
        r = simulate(law, PlantParams(), duration=2.0 / f, motion=Sine(math.radians(45), f))
        half = len(r.t) // 2
        widths.append(hysteresis_half_width(r.theta[half:], r.tau_hand[half:]))
    assert all(np.isfinite(widths)) and widths == sorted(widths)


def test_hands_off_release_returns_towards_centre():
    r = simulate(make_law("current_based"), PlantParams(), duration=4.0, theta0=math.radians(90))
    assert abs(r.theta[-1]) < math.radians(10)


def test_hand_torque_drives_the_wheel():
    push = 2.0
    r = simulate(make_law("spring", {"stiffness": 4.0}), PlantParams(), duration=3.0, hand=lambda t, th, om: push)
    assert r.theta[-1] == pytest.approx(push / 4.0, abs=0.06 / 4.0 + 1e-3)  # within the stiction band
    assert np.all(r.tau_hand == push)


def test_any_feel_law_object_works():
    @dataclasses.dataclass
    class Plain:
        id: str = "plain"

        def torque(self, x: LawInput) -> float:
            return -2.0 * x.theta

    a = simulate(Plain(), PlantParams(), duration=1.0, theta0=0.5)
    b = simulate(make_law("spring", {"stiffness": 2.0}), PlantParams(), duration=1.0, theta0=0.5)
    assert np.array_equal(a.theta, b.theta)


def test_bad_simulation_requests_are_refused():
    law = make_law("spring")
    with pytest.raises(ParameterError, match="not both"):
        simulate(law, PlantParams(), duration=1.0, motion=Sine(1, 1), hand=lambda t, a, b: 0.0)
    with pytest.raises(ParameterError, match="duration"):
        simulate(law, PlantParams(), duration=0.0)


def test_motions_are_what_they_say():
    tri = Triangle(1.0, 2.0)
    t = np.linspace(0.0, 2 * tri.period, 4001)
    theta, omega = tri.sample(t)
    assert theta.max() == pytest.approx(1.0, abs=1e-3) and theta.min() == pytest.approx(-1.0, abs=1e-3)
    assert set(np.abs(omega)) == {2.0} and tri(0.0) == (0.0, 2.0)
    assert np.allclose(np.diff(theta)[np.abs(np.diff(omega)) == 0], omega[1:][np.diff(omega) == 0] * (t[1] - t[0]))
    ramp = RampHold(0.5, 0.25)
    assert ramp(1.0) == (0.25, 0.25) and ramp(3.0) == (0.5, 0.0)
    for bad in (lambda: Sine(1.0, 0.0), lambda: Triangle(0.0, 1.0), lambda: RampHold(1.0, 0.0)):
        with pytest.raises(ParameterError):
            bad()
