"""The simulated participant: arm model against analytic responses, tremor band, rater monotonicity."""

import math

import numpy as np
import pytest

from conditions.handwheel import HandwheelDynamics, HandwheelParams
from protocol.participant import (
    DriverModelParams,
    HandMode,
    HandModel,
    HandPlan,
    Rater,
    RaterParams,
    derive_seed,
    felt_scores,
    tremor,
)

DT = 0.001


def run_hand(hand, seconds, tau_motor=lambda th, om: 0.0, params=HandwheelParams(coulomb=0.0, stiction=0.0)):
    wheel = HandwheelDynamics(params, DT)
    thetas = []
    for i in range(int(seconds / DT)):
        t = i * DT
        wheel.step(tau_motor(wheel.theta, wheel.omega), hand(t, wheel.theta, wheel.omega))
        thetas.append(wheel.theta)
    return np.array(thetas)


def test_hold_against_a_spring_reaches_the_static_equilibrium():
    # arm K_a pulls to target, the motor spring -K_s*theta pulls back: theta = K_a*target/(K_a+K_s)
    p = DriverModelParams(tremor_rms=0.0)
    target = math.radians(30)
    hand = HandModel(p, lambda t: HandPlan(HandMode.TRACK, target), seed=1, duration_s=5, dt=DT)
    k_s = 5.0
    theta = run_hand(hand, 5.0, tau_motor=lambda th, om: -k_s * th)
    expected = p.arm_stiffness * target / (p.arm_stiffness + k_s)
    assert theta[-1] == pytest.approx(expected, rel=1e-3)


def test_reaction_delay_holds_the_wheel_still_until_the_delay_has_passed():
    p = DriverModelParams(tremor_rms=0.0, reaction_delay_s=0.2)
    hand = HandModel(p, lambda t: HandPlan(HandMode.TRACK, 0.0 if t < 0.5 else 0.5), seed=1, duration_s=2, dt=DT)
    theta = run_hand(hand, 1.0)
    assert np.all(theta[: int(0.699 / DT)] == 0.0)
    assert theta[int(0.75 / DT)] > 0.0


def test_hands_off_applies_no_torque_and_push_is_capped():
    p = DriverModelParams(tremor_rms=0.0, push_torque=2.5)
    off = HandModel(p, lambda t: HandPlan(HandMode.OFF), seed=1, duration_s=1, dt=DT)
    assert off(0.0, 1.0, 1.0) == 0.0
    push = HandModel(p, lambda t: HandPlan(HandMode.PUSH, 10.0), seed=1, duration_s=1, dt=DT)
    assert push(0.0, 0.0, 0.0) == pytest.approx(2.5)
    track = HandModel(p, lambda t: HandPlan(HandMode.TRACK, -10.0), seed=1, duration_s=1, dt=DT)
    assert track(0.0, 0.0, 0.0) == pytest.approx(-p.max_torque)


def test_tremor_has_the_set_rms_and_its_power_in_the_8_to_12_hz_band():
    x = tremor(7, 20000, DT, 0.05, (8.0, 12.0))
    assert np.std(x) == pytest.approx(0.05, rel=1e-9)
    spectrum = np.abs(np.fft.rfft(x)) ** 2
    f = np.fft.rfftfreq(len(x), DT)
    in_band = spectrum[(f >= 8) & (f <= 12)].sum() / spectrum.sum()
    assert in_band == pytest.approx(1.0)
    assert np.array_equal(x, tremor(7, 20000, DT, 0.05, (8.0, 12.0)))  # seeded


def test_hand_time_origin_is_its_first_call():
    p = DriverModelParams(tremor_rms=0.0, reaction_delay_s=0.0)
    hand = HandModel(p, lambda t: HandPlan(HandMode.TRACK, 1.0 if t >= 1.0 else 0.0), seed=1, duration_s=3, dt=DT)
    assert hand(100.0, 0.0, 0.0) == 0.0
    assert hand(101.0, 0.0, 0.0) == pytest.approx(min(p.arm_stiffness * 1.0, p.max_torque))


GOOD = {"profile_error": [0.05], "residual_deg": [0.5], "return_time_s": [0.4], "overshoot_deg": [1.0],
        "oscillations": [0], "wall_stiffness": [45.0]}
BAD = {"profile_error": [0.9], "residual_deg": [18.0], "return_time_s": [math.nan], "overshoot_deg": [15.0],
       "oscillations": [3], "wall_stiffness": [math.nan]}
FACTORS = ["realism", "returnability", "stability", "hard_contact"]


def test_felt_scores_follow_the_measures():
    good, bad = felt_scores(GOOD, RaterParams()), felt_scores(BAD, RaterParams())
    for factor in FACTORS:
        assert 1.0 <= bad[factor] < good[factor] <= 10.0
    assert bad["hard_contact"] == 1.0  # no wall felt at all is the worst case
    assert felt_scores({}, RaterParams()) == {f: 1.0 for f in FACTORS}  # nothing felt: worst


def test_rater_is_seeded_on_the_scale_and_blind_to_labels():
    a, b = Rater(42), Rater(42)
    ra = a.rate("A", GOOD, FACTORS, (1, 10))
    assert ra == b.rate("A", GOOD, FACTORS, (1, 10))
    assert all(1 <= v <= 10 and isinstance(v, int) for v in ra.values())
    # identical measures under a different label differ only by noise, never systematically
    means_a = np.mean([list(Rater(s).rate("A", GOOD, FACTORS, (1, 10)).values()) for s in range(200)])
    means_b = np.mean([list(Rater(s).rate("B", GOOD, FACTORS, (1, 10)).values()) for s in range(200)])
    assert abs(means_a - means_b) < 0.2
    assert np.mean([list(Rater(s).rate("A", BAD, FACTORS, (1, 10)).values()) for s in range(200)]) < means_a - 4


def test_derive_seed_is_stable():
    assert derive_seed(1, "sub-01", "x") == derive_seed(1, "sub-01", "x") != derive_seed(1, "sub-02", "x")
    import hashlib

    assert derive_seed("a", 1) == int.from_bytes(hashlib.sha256(b"a\x1f1").digest()[:8], "big") >> 1
    assert 0 <= derive_seed("a", 1) < 2**63


def test_the_rater_reads_the_trial_summaries_in_its_own_units():
    from conditions.metrics import trial_measures
    from protocol.session import rater_measures

    t = np.arange(0.0, 2.0, DT)
    a = math.radians(30)
    theta = np.where(t < 0.5, a, a * np.exp(-(t - 0.5) / 0.1))
    ret = trial_measures("return", {"t": t, "theta": theta, "target": np.where(t < 0.5, a, np.nan)})
    lock = {"wall_stiffness_nm_per_rad": 45.0, "wall_penetration_rad": 0.02}
    sweep = {"hps_profile_error": 0.2, "loop_area_j": 1.0}
    got = rater_measures([("familiarisation", {"max_abs_angle_rad": 0.3}), ("return", ret), ("lock", lock),
                          ("lock", {"wall_stiffness_nm_per_rad": None}), ("sweep", sweep)])
    assert got["residual_deg"] == [pytest.approx(math.degrees(ret["residual_angle_rad"]))]
    assert got["overshoot_deg"] == [0.0] and got["oscillations"] == [0.0]
    assert got["return_time_s"] == [pytest.approx(0.1 * math.log(10), abs=DT)]
    assert got["wall_stiffness"][0] == 45.0 and math.isnan(got["wall_stiffness"][1])  # null in the journal
    assert got["profile_error"] == [0.2]
