"""Trial scripts: the plans in trial time and the summary measures against constructed signals."""

import math

import numpy as np
import pytest

from protocol.participant import HandMode
from protocol.trials import SweepTrial, build_trials, free_return_measures, wall_measures

DEG = math.pi / 180
TRIALS = {
    "familiarisation_s": 5.0,
    "return": {"angles_deg": [30, 60], "sides": ["left", "right"], "hold_s": 1.0, "record_s": 3.0,
               "ramp_deg_s": 60.0, "repeats": 1},
    "lock": {"sides": ["left", "right"], "hold_s": 1.0, "timeout_s": 10.0},
    "sweep": {"frequencies_hz": [0.05, 2.0], "amplitude_deg": 30.0, "cycles": 2.0, "min_duration_s": 5.0},
}


def test_trial_list_order_ids_and_durations():
    trials = build_trials(TRIALS, 120 * DEG)
    assert [t.trial_id for t in trials] == [
        "familiarisation", "return-left-30", "return-left-60", "return-right-30", "return-right-60",
        "lock-left", "lock-right", "sweep-0.05hz", "sweep-2hz"]
    ret = trials[4]
    assert ret.angle == pytest.approx(-60 * DEG)
    assert ret.duration_s == pytest.approx(1.0 + 1.0 + 3.0)  # ramp 60 deg at 60 deg/s, hold, record
    assert trials[7].duration_s == pytest.approx(40.0) and trials[8].duration_s == pytest.approx(5.0)
    assert len({t.trial_id for t in trials}) == len(trials)


def test_return_plan_ramps_holds_and_lets_go():
    trial = build_trials(TRIALS, 120 * DEG)[2]  # left 60
    assert trial.plan(0.5).target == pytest.approx(30 * DEG)
    assert trial.plan(1.5) .target == pytest.approx(60 * DEG) and trial.plan(1.5).mode is HandMode.TRACK
    assert trial.plan(2.01).mode is HandMode.OFF and math.isnan(trial.target_angle(2.5))
    assert trial.cue(2.5).startswith("LET GO")


def test_lock_plan_pushes_past_the_lock():
    lock = build_trials(TRIALS, 120 * DEG)[6]
    late = lock.plan(lock.approach_s)
    assert late.mode is HandMode.PUSH and late.target < -120 * DEG


def test_free_return_measures_of_a_damped_oscillation():
    # theta = A e^{-s t} cos(w_d t) has its extremes at t_k = (k pi - atan(s / w_d)) / w_d, k >= 1
    t = np.arange(0, 5, 0.001)
    a, w, zeta = 40 * DEG, 2 * math.pi, 0.2
    sigma, wd = zeta * w, w * math.sqrt(1 - zeta**2)
    theta = a * np.exp(-sigma * t) * np.cos(wd * t)
    m = free_return_measures(t, theta, a)
    extremes = [40 * math.exp(-sigma * tk) * abs(math.cos(wd * tk))
                for tk in ((k * math.pi - math.atan(sigma / wd)) / wd for k in range(1, 20))]
    assert m["overshoot_deg"] == pytest.approx(extremes[0], rel=1e-4)
    from scipy.optimize import brentq

    first_in = brentq(lambda x: 40 * math.exp(-sigma * x) * math.cos(wd * x) - 2.0, 0.0, math.pi / (2 * wd))
    assert m["return_time_s"] == pytest.approx(first_in, abs=0.0011)  # to the sample
    # each extreme beyond the +-2 deg band on the far side is one crossing of the band
    assert m["oscillations"] == sum(e > 2.0 for e in extremes)
    assert abs(m["residual_deg"]) < 0.5


def test_a_stuck_wheel_never_returns():
    t = np.arange(0, 3, 0.001)
    m = free_return_measures(t, np.full_like(t, -20 * DEG), -20 * DEG)
    assert math.isnan(m["return_time_s"]) and m["residual_deg"] == pytest.approx(20) and m["oscillations"] == 0


def test_wall_measures_recover_a_linear_wall():
    theta = np.linspace(0, 130 * DEG, 2000)
    k = 50.0
    tau = np.where(theta > 120 * DEG, -k * (theta - 120 * DEG), 0.0)
    m = wall_measures(theta, tau, 1.0, 120 * DEG)
    assert m["contact"] and m["wall_stiffness"] == pytest.approx(k)
    assert m["penetration_deg"] == pytest.approx(10, rel=1e-3)
    right = wall_measures(-theta, -tau, -1.0, 120 * DEG)
    assert right["wall_stiffness"] == pytest.approx(k)
    none = wall_measures(theta * 0.5, tau * 0, 1.0, 120 * DEG)
    assert not none["contact"] and math.isnan(none["wall_stiffness"])


def test_sweep_tracking_error_of_a_lagged_sine():
    trial = SweepTrial("s", "sweep", 2.0, "", frequency_hz=1.0, amplitude=10 * DEG, cycles=2)
    t = np.arange(0, 2, 0.001)
    target = np.array([trial.target_angle(x) for x in t])
    lag = 0.05
    theta = 10 * DEG * np.sin(2 * math.pi * (t - lag))
    m = trial.summarize({"t": t, "theta": theta, "target": target}, 120 * DEG)
    # |sin(a) - sin(a - d)| has amplitude 2 sin(d/2): RMS = that / sqrt(2)
    amp = 10 * 2 * math.sin(math.pi * lag)
    assert m["tracking_rms_deg"] == pytest.approx(amp / math.sqrt(2), rel=1e-3)
    assert m["tracking_peak_deg"] == pytest.approx(amp, rel=1e-3)
