"""The feel-gain fit of the paper's third tuning step (conditions.tuning)."""

import math

import numpy as np
import pytest

from conditions.closed_loop import simulate
from conditions.errors import ParameterError
from conditions.laws import make_law
from conditions.motions import Sine
from conditions.params import plant_params_from_mapping
from conditions.metrics import profile_error
from conditions.tuning import fit_feel_gain
from study.config import load_config

PLANT = plant_params_from_mapping({})
MOTION = Sine(math.radians(90), 0.2)


def felt(g: float) -> np.ndarray:
    return simulate(make_law("current_based", {"g_feel": g}), PLANT, duration=10.0, motion=MOTION).tau_hand


def test_felt_torque_is_affine_in_the_feel_gain():
    """The invariant the closed-form fit rests on: with a prescribed motion, felt(G) = felt(0) + G*slope."""
    at0, at1, at03 = felt(0.0), felt(1.0), felt(0.3)
    np.testing.assert_allclose(at03, at0 + 0.3 * (at1 - at0), rtol=0, atol=1e-12)


def test_fitted_gain_is_the_least_squares_minimum():
    fit = fit_feel_gain(PLANT)
    reference = simulate(make_law("hps"), PLANT, duration=10.0, motion=MOTION).tau_hand
    at_fit = profile_error(felt(fit.g_feel), reference)
    assert at_fit == pytest.approx(fit.error_after, rel=1e-9)
    for dg in (-0.05, 0.05):
        assert profile_error(felt(fit.g_feel + dg), reference) > at_fit
    assert fit.error_after < fit.error_before


def test_shipped_study_uses_the_fitted_gain():
    config = load_config(None)
    law_params = config.to_mapping()["conditions"]["current_based"]
    fit = fit_feel_gain(config.plant_params(), law_params, walls=config.wall_params())
    assert law_params["g_feel"] == pytest.approx(fit.g_feel, abs=0.01)


def test_bad_fitting_motion_is_refused():
    with pytest.raises(ParameterError, match="fitting motion"):
        fit_feel_gain(PLANT, frequency_hz=0.0)


def test_shipped_study_roadwheel_follows_the_handwheel():
    """The study's rig meets the paper's first requirement (position tracking) under tyre load."""
    config = load_config(None)
    plant = config.plant_params()
    law = make_law("current_based", config.to_mapping()["conditions"]["current_based"], walls=config.wall_params())
    r = simulate(law, plant, duration=10.0, motion=MOTION)
    steady = slice(5000, None)  # the second cycle
    ratio = np.max(np.abs(r.theta_rw[steady])) / (np.max(np.abs(r.theta[steady])) / r.steering_ratio)
    assert ratio >= 0.9
    paper = simulate(law, PLANT, duration=10.0, motion=MOTION)  # the paper's gains, for contrast
    assert np.max(np.abs(paper.theta_rw[steady])) / (np.max(np.abs(paper.theta[steady])) / paper.steering_ratio) < 0.5
