"""Binding a scalar function's constants by name: the bound function runs the function's own code."""

import math

import pytest

from conditions.errors import ParameterError
from conditions.handwheel import HandwheelParams, handwheel_step, stick_slip_step
from conditions.scalar import bind, constant_names, constants, with_constants
from conditions.walls import WallParams, lock_torque, wall_torque


def test_bound_stick_slip_step_is_the_step_with_the_wheels_constants():
    """bind reads the constants by name: the same result as handwheel_step, which passes p's fields one by one."""
    p = HandwheelParams(inertia=0.03, damping=0.2, coulomb=0.04, stiction=0.07)
    step = bind(stick_slip_step, p)
    assert step.__code__ is stick_slip_step.__code__  # the physics itself, not a copy
    for theta, omega, tau in ((0.1, 0.0, 0.05), (0.1, 0.0, 0.5), (-1.0, 2.0, -0.3), (0.0, -0.01, 0.06)):
        assert step(theta, omega, tau, 0.001) == handwheel_step(p, theta, omega, tau, 0.001)


def test_bound_walls_give_wall_torque():
    walls = WallParams(k_lock=40.0, preload=1.0)
    wall = bind(lock_torque, walls)
    assert constant_names(lock_torque)[0] == "lock_angle"
    for theta in (0.0, walls.lock_angle + 0.01, -walls.lock_angle - 0.05, walls.lock_angle + 1.0):
        assert wall(theta, 0.3) == wall_torque(theta, 0.3, walls)
    assert wall(walls.lock_angle + 0.01, 0.0) == pytest.approx(-1.0 - 40.0 * 0.01)  # eq. (10) with tau_ll0


def test_with_constants_refuses_a_wrong_number_of_constants():
    values = constants(lock_torque, WallParams())
    with pytest.raises(ParameterError, match="lock_torque takes 6 constants"):
        with_constants(lock_torque, values[:-1])
    with pytest.raises(ParameterError, match="needs a constant 'lock_angle'"):
        bind(lock_torque, {"k_lock": 1.0})
    assert with_constants(lock_torque, values)(math.inf, 0.0) == 0.0  # beyond the margin: nothing
