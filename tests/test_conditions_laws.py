"""The feel laws and the walls: symmetry, the paper's terms, walls continuity, cut-off, passivity."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conditions.errors import ParameterError
from conditions.laws import CONDITIONS, LAWS, LawInput, make_law
from conditions.walls import WallParams, wall_torque

finite = st.floats(-4.0, 4.0, allow_nan=False)
WALLS = WallParams()


@settings(max_examples=300, deadline=None, derandomize=True)
@given(law_id=st.sampled_from(sorted(LAWS)), theta=finite, omega=st.floats(-20, 20), current=st.floats(-30, 30),
       speed=st.floats(0.0, 60.0))
def test_laws_are_odd(law_id, theta, omega, current, speed):
    """Mirroring the state (angle, rate, current) mirrors the torque; speed is not mirrored."""
    law = make_law(law_id, walls=WALLS)
    a = law.torque(LawInput(theta, omega, current, speed))
    b = law.torque(LawInput(-theta, -omega, -current, speed))
    assert a == pytest.approx(-b, abs=1e-12)


def test_current_based_is_eq_6_to_10():
    law = make_law("current_based", walls=WALLS)
    theta, omega, i, v = 0.7, 1.0, 4.0, 60 / 3.6  # omega beyond the friction band: sign = +1
    assist = 0.3 * theta**2 - 0.003 * 60.0
    assert law.torque(LawInput(theta, omega, i, v)) == pytest.approx(-(0.581 * i - assist) - 0.02 * theta)
    beyond = WALLS.lock_angle + 0.05
    inside = law.torque(LawInput(beyond, 0.0, i, v)) - wall_torque(beyond, 0.0, WALLS)
    assert inside == pytest.approx(-(0.581 * i - 0.3 * beyond**2) - 0.02 * beyond)
    assert wall_torque(beyond, 0.0, WALLS) == pytest.approx(-50.0 * 0.05)


def test_current_based_switches_for_the_paper_figures():
    law = make_law("current_based", {"assist": False, "kfc": 0.0, "walls": False})
    assert law.walls is None
    assert law.torque(LawInput(3.0, 2.0, 5.0, 16.7)) == pytest.approx(-0.581 * 5.0)


def test_torque_map_is_continuous_at_its_linear_region_and_grows_with_speed():
    law = make_law("torque_map")
    lin = law.params.linear_angle
    at = [law.torque(LawInput(lin + d, 0.0, 0.0, 16.7)) for d in (-1e-9, 1e-9)]
    assert at[0] == pytest.approx(at[1], rel=1e-6)
    assert law.torque(LawInput(1.0, 0.0, 0.0, 16.7)) == pytest.approx(-3.0 * law.speed_gain(16.7))
    gains = [law.speed_gain(v / 3.6) for v in (0, 30, 60, 90, 120, 200)]
    assert gains[0] == pytest.approx(0.3) and gains[4] == pytest.approx(1.0, rel=1e-3) and gains[5] == gains[4]
    assert gains == sorted(gains)


def test_hps_shares_the_load_with_its_assist():
    law = make_law("hps")
    for load, v in ((1.0, 0.0), (5.0, 16.7), (-8.0, 30.0)):
        d = law.driver_torque(load, v)
        assert d + law.boost(v) * d * abs(d) == pytest.approx(load)
        assert abs(d) < abs(load)
    assert law.boost(0.0) > law.boost(30.0)  # lighter when parking


def test_spring_and_torque_map_have_no_walls_by_default_current_based_has():
    assert make_law("spring", walls=WALLS).walls is None
    assert make_law("torque_map", walls=WALLS).walls is None
    assert make_law("current_based", walls=WALLS).walls is WALLS
    assert make_law("spring", {"walls": True}).walls == WallParams()
    assert set(CONDITIONS) <= set(LAWS)


@pytest.mark.parametrize(
    "law_id, params, field",
    [
        ("torque_map", {"k_alpha": -1.0}, "conditions.torque_map.k_alpha"),
        ("current_based", {"kfc": "x"}, "conditions.current_based.kfc"),
        ("current_based", {"gfeel": 1.0}, "conditions.current_based.gfeel"),
        ("spring", {"walls": 1}, "conditions.spring.walls"),
        ("hps", {"efficiency": 1.5}, "conditions.hps.efficiency"),
        ("spring", {"stiffness": math.nan}, "conditions.spring.stiffness"),
    ],
)
def test_law_parameter_errors_name_the_field(law_id, params, field):
    with pytest.raises(ParameterError) as exc:
        make_law(law_id, params)
    assert str(exc.value).startswith(field)


def test_unknown_law_lists_the_known_ids():
    with pytest.raises(ParameterError, match="known laws: spring, torque_map, current_based, hps"):
        make_law("bungee")


def test_to_mapping_round_trips():
    for law_id in LAWS:
        law = make_law(law_id, {"walls": False})
        assert make_law(law_id, law.to_mapping()).to_mapping() == law.to_mapping()


# ---- walls -------------------------------------------------------------------------------------

@settings(max_examples=300, deadline=None, derandomize=True)
@given(theta=st.floats(-2 * math.pi / 3, 2 * math.pi / 3), omega=st.floats(-50, 50))
def test_walls_are_zero_inside_the_range(theta, omega):
    assert wall_torque(theta, omega, WALLS) == 0.0


@pytest.mark.parametrize("side", [1.0, -1.0])
@pytest.mark.parametrize("omega", [0.0, 3.0, -3.0])
def test_walls_are_continuous_at_the_limit_and_push_back(side, omega):
    lock = WALLS.lock_angle
    eps = 1e-9
    assert abs(wall_torque(side * (lock + eps), omega, WALLS)) < 1e-6
    for pen in (0.001, 0.01, 0.1, 0.2):
        tau = wall_torque(side * (lock + pen), omega, WALLS)
        assert tau * side <= 0.0  # never pulls the wheel further in
    # eq. (10): K_lock * penetration, at rest
    assert wall_torque(side * (lock + 0.1), 0.0, WALLS) == pytest.approx(-side * 50.0 * 0.1)


def test_walls_cut_off_beyond_lock_plus_margin():
    beyond = WALLS.lock_angle + WALLS.cutoff_margin + 1e-6
    assert wall_torque(beyond, 0.0, WALLS) == 0.0 and wall_torque(-beyond, 0.0, WALLS) == 0.0
    assert wall_torque(beyond - 2e-6, 0.0, WALLS) < -10.0


def test_wall_params_from_the_lock_table():
    w = WallParams.from_mapping({"lock_angle_deg": 90, "k_lock": 40, "cutoff_margin_deg": 10})
    assert w.lock_angle == pytest.approx(math.pi / 2) and w.k_lock == 40.0
    assert WallParams.from_mapping(w.to_mapping()) == w
    for table, message in (
        ({"lock_angle_deg": -3}, "lock.lock_angle_deg must be > 0, got -3"),
        ({"k": 1}, "lock.k is not a known parameter"),
        ({"damping": True}, "lock.damping must be a number"),
    ):
        with pytest.raises(ParameterError, match=message):
            WallParams.from_mapping(table)


def _bounce(k_lock: float, b: float, wall_damping: float, dt: float = 0.001, J: float = 0.019, omega_in: float = 2.0):
    """A wheel coasting into the right wall; the wall is sampled and held (ZOH) every dt, the wheel
    J*w' + b*w = tau moves continuously (exact solution over each hold). Returns (KE in, KE out)."""
    walls = WallParams(k_lock=k_lock, damping=wall_damping, cutoff_margin=1.0)
    theta, omega = walls.lock_angle, omega_in
    for _ in range(20000):
        tau = wall_torque(theta, omega, walls)
        if b > 0:
            a = math.exp(-b * dt / J)
            w_inf = tau / b
            theta += w_inf * dt + (omega - w_inf) * (J / b) * (1 - a)
            omega = w_inf + (omega - w_inf) * a
        else:
            theta += omega * dt + tau * dt * dt / (2 * J)
            omega += tau * dt / J
        if theta < walls.lock_angle and omega < 0:
            break
    return 0.5 * J * omega_in**2, 0.5 * J * omega**2


def test_wall_at_k_lock_50_and_1ms_injects_no_energy():
    """Colgate & Schenkel: b > K*T/2 + B; with the paper's b = 0.368 and K = 50, T = 1 ms it is passive."""
    e_in, e_out = _bounce(50.0, 0.368, WALLS.damping)
    assert e_out < e_in
    e_in, e_out = _bounce(50.0, 0.368, 0.0)
    assert e_out < e_in


def test_the_passivity_check_can_fail():
    """Without physical damping the sampled wall does inject energy (the bounce comes out faster)."""
    e_in, e_out = _bounce(50.0, 0.0, 0.0)
    assert e_out > e_in
