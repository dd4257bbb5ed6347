"""Trial scripts: the plans in trial time and the summary measures against constructed signals."""

import math

import numpy as np
import pytest

from protocol.participant import HandMode
from conditions.metrics import EVERY_TRIAL_MEASURES, TRIAL_MEASURES
from protocol.trials import LockTrial, ReturnTrial, SweepTrial, build_trials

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


def _released(trial, t, after):
    """Telemetry columns of a return trial: the target until the let-go cue, then `after(t - release_t)`."""
    target = np.array([trial.target_angle(x) for x in t])
    theta = np.where(np.isnan(target), after(t - trial.release_t), target)
    return {"t": t, "theta": theta, "target": target, "tau_cmd": np.zeros_like(t)}


def test_return_summary_of_a_damped_oscillation_from_the_let_go_cue():
    # theta = A e^{-s t} cos(w_d t) has its extremes at t_k = (k pi - atan(s / w_d)) / w_d, k >= 1
    a, w, zeta = 40 * DEG, 2 * math.pi, 0.2
    sigma, wd = zeta * w, w * math.sqrt(1 - zeta**2)
    trial = ReturnTrial("r", "return", 7.0, "", angle=a, ramp_speed=40 * DEG, hold_s=1.0)  # let go at 2 s
    t = np.arange(0, 7, 0.001)
    m = trial.summarize(_released(trial, t, lambda s: a * np.exp(-sigma * s) * np.cos(wd * s)), 120 * DEG)
    assert m["angle_at_release_rad"] == pytest.approx(a)
    record = t[-1] - trial.release_t
    extremes = [40 * math.exp(-sigma * tk) * abs(math.cos(wd * tk))
                for tk in ((k * math.pi - math.atan(sigma / wd)) / wd for k in range(1, 20)) if tk < record]
    assert m["overshoot_rad"] == pytest.approx(extremes[0] * DEG, rel=1e-4)
    assert m["overshoot_ratio"] == pytest.approx(extremes[0] / 40, rel=1e-4)
    from scipy.optimize import brentq

    # the return ends at 10 % of the release angle (4 deg here)
    first_in = brentq(lambda x: 40 * math.exp(-sigma * x) * math.cos(wd * x) - 4.0, 0.0, math.pi / (2 * wd))
    assert m["return_time_s"] == pytest.approx(first_in, abs=0.0011)  # to the sample
    # each extreme beyond the 2 % band (0.8 deg) on the far side is one crossing of the band
    assert m["oscillations"] == sum(e > 0.8 for e in extremes)
    assert abs(m["residual_angle_rad"]) < 0.5 * DEG


def test_a_stuck_wheel_never_returns():
    trial = ReturnTrial("r", "return", 4.0, "", angle=-20 * DEG, ramp_speed=20 * DEG, hold_s=0.5)
    t = np.arange(0, 4, 0.001)
    m = trial.summarize(_released(trial, t, lambda s: np.full_like(s, -20 * DEG)), 120 * DEG)
    assert math.isnan(m["return_time_s"])
    assert m["settling_time_s"] == 0.0  # it rests where it was let go: settled at once, around its final angle
    assert m["residual_angle_rad"] == pytest.approx(20 * DEG) and m["oscillations"] == 0


def test_lock_summary_recovers_a_linear_wall():
    theta = np.linspace(0, 130 * DEG, 2000)
    t = np.linspace(0, 2, 2000)
    k = 50.0
    tau = np.where(theta > 120 * DEG, -k * (theta - 120 * DEG), 0.0)
    left = LockTrial("l", "lock", 2.0, "", side=1.0)
    m = left.summarize({"t": t, "theta": theta, "tau_cmd": tau}, 120 * DEG)
    assert m["wall_contacts"] == 1 and m["wall_stiffness_nm_per_rad"] == pytest.approx(k)
    assert m["wall_penetration_rad"] == pytest.approx(10 * DEG, rel=1e-3)
    assert m["peak_wall_torque_nm"] == pytest.approx(k * 10 * DEG, rel=1e-3)
    right = LockTrial("r", "lock", 2.0, "", side=-1.0)
    assert right.summarize({"t": t, "theta": -theta, "tau_cmd": -tau}, 120 * DEG)["wall_stiffness_nm_per_rad"] == (
        pytest.approx(k))
    none = left.summarize({"t": t, "theta": theta * 0.5, "tau_cmd": tau * 0}, 120 * DEG)
    assert none["wall_contacts"] == 0 and math.isnan(none["wall_stiffness_nm_per_rad"])


def test_sweep_tracking_error_of_a_lagged_sine():
    trial = SweepTrial("s", "sweep", 2.0, "", frequency_hz=1.0, amplitude=10 * DEG, cycles=2)
    t = np.arange(0, 2, 0.001)
    target = np.array([trial.target_angle(x) for x in t])
    lag = 0.05
    theta = 10 * DEG * np.sin(2 * math.pi * (t - lag))
    m = trial.summarize({"t": t, "theta": theta, "target": target}, 120 * DEG)
    # |sin(a) - sin(a - d)| has amplitude 2 sin(d/2): RMS = that / sqrt(2)
    amp = 10 * DEG * 2 * math.sin(math.pi * lag)
    assert m["target_error_rms_rad"] == pytest.approx(amp / math.sqrt(2), rel=1e-3)
    assert m["target_error_peak_rad"] == pytest.approx(amp, rel=1e-3)
    assert m["frequency_hz"] == 1.0 and m["max_abs_angle_rad"] == pytest.approx(10 * DEG, rel=1e-6)


def test_every_summary_has_its_types_measures_and_the_roadwheel_tracking_error():
    t = np.arange(0, 1, 0.001)
    theta = 0.2 * np.sin(2 * math.pi * t)
    cols = {"t": t, "theta": theta, "theta_rw": theta / 16 - 0.001, "tau_cmd": -theta,
            "target": np.full_like(t, np.nan)}  # the roadwheel 1 mrad behind: 16 mrad at the handwheel
    for trial in build_trials(TRIALS, 120 * DEG):
        m = trial.summarize(cols, 120 * DEG, steering_ratio=16.0)
        assert set(m) == set(EVERY_TRIAL_MEASURES + TRIAL_MEASURES[trial.trial_type]), trial.trial_id
        assert m["tracking_error_peak_rad"] == pytest.approx(0.016)
        assert m["tracking_error_rms_rad"] == pytest.approx(0.016)
    assert math.isnan(build_trials(TRIALS, 120 * DEG)[0].summarize(cols, 120 * DEG)["tracking_error_rms_rad"])
