"""Metrics against signals whose values are known in closed form."""

import math

import numpy as np
import pytest

from conditions import metrics

t = np.linspace(0.0, 5.0, 5001)


def test_overshoot_return_and_settling_of_a_damped_return():
    """theta = A e^{-zeta wn t}(cos wd t + ...) released at A: overshoot A exp(-pi zeta / sqrt(1-zeta^2))."""
    A, wn, z = 1.0, 6.0, 0.3
    wd = wn * math.sqrt(1 - z * z)
    theta = A * np.exp(-z * wn * t) * (np.cos(wd * t) + z * wn / wd * np.sin(wd * t))
    assert metrics.overshoot(theta) == pytest.approx(A * math.exp(-math.pi * z / math.sqrt(1 - z * z)), rel=1e-3)
    # first time below 10 %: before the first zero crossing at wd t = pi - atan(wd / (z wn))
    first_zero = (math.pi - math.atan(wd / (z * wn))) / wd
    assert 0 < metrics.return_time(t, theta, 0.1) < first_zero
    band = 0.05
    ts = metrics.settling_time(t, theta, band)
    assert np.all(np.abs(theta[t >= ts]) <= band) and np.abs(theta[t < ts][-1]) > band


def test_monotone_return_has_no_overshoot_and_exact_return_time():
    theta = -0.8 * np.exp(-t / 0.5)  # a release from the right side
    assert metrics.overshoot(theta) == 0.0
    assert metrics.return_time(t, theta, 0.1) == pytest.approx(0.5 * math.log(10), abs=1e-3)
    # mean over the last 100 samples (t in [4.901, 5]) of 0.8 e^{-t/0.5}: the integral mean
    t0, t1 = t[-100], t[-1]
    mean = 0.8 * 0.5 * (math.exp(-t0 / 0.5) - math.exp(-t1 / 0.5)) / (t1 - t0)
    assert metrics.residual_angle(theta) == pytest.approx(mean, rel=1e-2)


def test_nan_when_not_computable():
    assert math.isnan(metrics.return_time(t, np.ones_like(t)))
    assert math.isnan(metrics.settling_time(t, np.ones_like(t), 0.1))
    assert math.isnan(metrics.hysteresis_half_width(t, np.ones_like(t)))
    with pytest.raises(ValueError):
        metrics.loop_area(t, t[:-1])


def test_loop_area_and_hysteresis_of_an_ellipse():
    w = 2 * math.pi
    theta = np.sin(w * t)
    tau = 2.0 * np.cos(w * t)  # axis-aligned ellipse, 5 cycles
    assert metrics.loop_area(theta, tau) == pytest.approx(5 * math.pi * 1.0 * 2.0, rel=1e-3)
    assert metrics.rectangularity(theta, tau, cycles=5) == pytest.approx(math.pi / 4, rel=1e-3)
    # tilted by a spring: tau = 3 theta + 2 cos -> zero where tan(wt) = -2/3, |theta| = 2/sqrt(13)
    tilted = 3.0 * theta + tau
    assert metrics.hysteresis_half_width(theta, tilted) == pytest.approx(2.0 / math.sqrt(13.0), rel=1e-4)


def test_tracking_error():
    peak, rms = metrics.tracking_error(np.sin(w := 2 * math.pi * t), 0.9 * np.sin(w))
    assert peak == pytest.approx(0.1, rel=1e-4) and rms == pytest.approx(0.1 / math.sqrt(2), rel=1e-3)
