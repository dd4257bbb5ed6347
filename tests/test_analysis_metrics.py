"""Objective metrics against analytic signals."""

import math

import numpy as np
import pandas as pd
import pytest
from scipy.optimize import brentq

from analysis import metrics
from analysis.synthetic import return_response

DT = 1e-3


def test_exponential_return_has_the_analytic_times_and_no_overshoot():
    tau, theta0 = 0.25, math.radians(90)
    t = np.arange(0, 10 * tau, DT)
    m = metrics.return_metrics(t, theta0 * np.exp(-t / tau))
    assert m["return_time_s"] == pytest.approx(tau * math.log(1 / metrics.RETURN_BAND), abs=2 * DT)
    assert m["settling_time_s"] == pytest.approx(tau * math.log(1 / metrics.SETTLE_BAND), abs=2 * DT)
    assert m["overshoot_rad"] == 0.0 and m["overshoot_ratio"] == 0.0
    assert m["oscillations"] == 0
    assert m["residual_angle_rad"] == pytest.approx(0.0, abs=theta0 * 1e-3)


def test_residual_angle_of_a_return_stopped_off_centre():
    t = np.arange(0, 3.0, DT)
    offset = math.radians(4)
    m = metrics.return_metrics(t, offset + (math.radians(60) - offset) * np.exp(-t / 0.2))
    assert m["residual_angle_rad"] == pytest.approx(offset, rel=1e-3)
    assert math.isnan(m["return_time_s"])  # never inside 5 % of the release angle (4 deg > 3 deg)


@pytest.mark.parametrize("zeta", [0.1, 0.15, 0.35, 0.7])
def test_damped_oscillator_overshoot_crossings_and_return_time(zeta):
    wn, theta0 = 2 * math.pi * 1.5, math.radians(-60)
    t = np.arange(0, 8.0, DT)
    theta, _ = return_response(t, theta0, zeta, wn)
    m = metrics.return_metrics(t, theta)
    q = math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))  # ratio of successive extremes
    assert m["overshoot_ratio"] == pytest.approx(q, rel=1e-4)
    assert m["overshoot_rad"] == pytest.approx(q * abs(theta0), rel=1e-4)
    # a crossing counts when the next extreme (theta0 q^k) exceeds the 2 % band
    expected = sum(1 for k in range(1, 100) if q**k > metrics.SETTLE_BAND)
    assert m["oscillations"] == expected
    first = brentq(lambda s: abs(return_response(np.array([s]), theta0, zeta, wn)[0][0]) - 0.05 * abs(theta0),
                   0.0, (math.pi - math.acos(zeta)) / (wn * math.sqrt(1 - zeta**2)))  # first zero crossing
    assert m["return_time_s"] == pytest.approx(first, abs=2 * DT)


def test_release_index_is_after_the_last_held_sample():
    hand = np.array([0.5, 0.4, 0.3, 0.01, 0.0, 0.0])
    assert metrics.release_index(hand) == 3
    assert metrics.release_index(np.zeros(4)) == 0
    assert metrics.release_index(np.full(4, np.nan)) == 0
    assert metrics.release_index(None) == 0


@pytest.mark.parametrize("phi", [0.1, 0.4, 1.0])
def test_ellipse_loop_half_width_and_area(phi):
    amp, torque, f = math.radians(30), 2.0, 0.5
    t = np.arange(0, 3 / f, DT)
    w = 2 * math.pi * f
    theta = amp * np.sin(w * t)
    tau = -torque * np.sin(w * t + phi)
    assert metrics.hysteresis_half_width(theta, tau) == pytest.approx(amp * math.sin(phi), rel=1e-4)
    m = metrics.sweep_metrics(t, theta, tau, f)
    assert m["loop_area_j"] == pytest.approx(math.pi * amp * torque * math.sin(phi), rel=1e-4)
    assert m["hysteresis_half_width_rad"] == pytest.approx(amp * math.sin(phi), rel=1e-4)


def test_sweep_uses_whole_cycles_only():
    f, amp = 1.0, 0.5
    t = np.arange(0, 2.5, DT)  # two and a half cycles: the half must not count
    w = 2 * math.pi * f
    m = metrics.sweep_metrics(t, amp * np.sin(w * t), -np.sin(w * t + 0.5), f)
    assert m["loop_area_j"] == pytest.approx(math.pi * amp * math.sin(0.5), rel=1e-3)


def test_dominant_frequency_of_a_sine():
    t = np.arange(0, 20, DT)
    assert metrics.dominant_frequency(t, np.sin(2 * math.pi * 0.2 * t)) == pytest.approx(0.2, abs=0.05)


def test_lock_wall_penetration_peak_torque_and_rebound():
    lock, k, depth, back = math.radians(120), 30.0, 0.04, 0.08
    t = np.arange(0, 3, DT)
    inside = np.clip(t, 0, 1) * lock
    press = np.where((t > 1) & (t < 2), depth * np.sin(math.pi * (t - 1)), 0.0)
    retreat = np.where(t >= 2, -back * np.sin(math.pi * np.clip(t - 2, 0, 1) / 2), 0.0)
    for side in (1.0, -1.0):
        theta = side * (inside + press + retreat)
        tau = -side * k * np.maximum(np.abs(theta) - lock, 0.0)
        m = metrics.lock_metrics(t, theta, tau, lock, side)
        assert m["wall_penetration_rad"] == pytest.approx(depth, rel=1e-4)
        assert m["peak_wall_torque_nm"] == pytest.approx(k * depth, rel=1e-4)
        assert m["rebound_rad"] == pytest.approx(back, rel=1e-3)
        assert m["wall_contacts"] == 1


def test_lock_without_contact_has_zero_wall_measures():
    t = np.arange(0, 1, DT)
    m = metrics.lock_metrics(t, 0.5 * t, np.zeros_like(t), math.radians(120), 1.0)
    assert m["wall_contacts"] == 0 and m["peak_wall_torque_nm"] == 0 and m["wall_penetration_rad"] == 0


def test_tracking_error_of_a_delayed_sine():
    amp, f, delay = 0.5, 1.0, 0.005
    t = np.arange(0, 2, DT)
    w = 2 * math.pi * f
    peak, rms = metrics.tracking_error(amp * np.sin(w * t), amp * np.sin(w * (t - delay)))
    assert peak == pytest.approx(2 * amp * math.sin(w * delay / 2), rel=1e-4)
    assert rms == pytest.approx(2 * amp * math.sin(w * delay / 2) / math.sqrt(2), rel=1e-3)


def test_trial_side_from_target_or_data():
    assert metrics.trial_side({"side": "left"}, np.zeros(3)) == 1.0
    assert metrics.trial_side({"side": "right"}, np.zeros(3)) == -1.0
    assert metrics.trial_side({}, np.array([0.0, -0.3, -2.0])) == -1.0


def test_correlation_of_a_monotone_metric_is_one():
    subjects = [f"sub-{i:02d}" for i in range(1, 7)]
    rows, ratings = [], []
    for i, s in enumerate(subjects):
        for j, c in enumerate(["a", "b", "c"]):
            value = 1.0 + i + 10 * j
            rows.append({"participant_id": s, "condition": c, "trial_type": "return", "frequency_hz": np.nan,
                         **{k: np.nan for k in metrics.METRIC_COLUMNS}, "overshoot_rad": value})
            ratings.append({"participant_id": s, "condition": c, "factor": "stability", "rating": -value})
    out = metrics.metric_rating_correlations(pd.DataFrame(rows), pd.DataFrame(ratings))
    row = out[out["metric"] == "overshoot_rad"].iloc[0]
    assert row["n"] == 18 and row["rho"] == pytest.approx(-1.0)
    assert set(out["metric"]) == {"overshoot_rad"}
