"""Kinematics: manoeuvre limits, angle wrapping and the compiled integration step vs its oracle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import swarmguard
from swarmguard.kinematics import (
    _wrap,
    advance,
    advance_reference,
    gamma_rate_limit,
    psi_rate_limit,
    wrap_angle,
)
from swarmguard.params import GRAVITY, FlightParams
from swarmguard.rules import RULE_NAMES

G = GRAVITY


def make_params(
    n: int,
    *,
    dt: float = 0.05,
    planar: bool = False,
    k_psi=2.0,
    k_gamma=2.0,
    psi_rate_max=0.5,
    gamma_rate_max=0.4,
    gamma_max=0.5,
) -> FlightParams:
    def full(v):
        return np.ascontiguousarray(np.broadcast_to(np.asarray(v, dtype=float), (n,)))

    return FlightParams(
        dt=float(dt),
        planar=bool(planar),
        max_neighbors=12,
        follow_redraw_steps=100,
        seed=0,
        n_swarms=1,
        rule_names=RULE_NAMES,
        weights=np.ones((n, len(RULE_NAMES))),
        k_psi=full(k_psi),
        k_gamma=full(k_gamma),
        psi_rate_max=full(psi_rate_max),
        gamma_rate_max=full(gamma_rate_max),
        gamma_max=full(gamma_max),
        detection=full(500.0),
        min_interval=full(60.0),
        collision_radius=full(5.0),
        waypoints=np.empty((0, 3)),
        waypoint_last=np.full(n, -1, dtype=np.int64),
        capture_radius=full(100.0),
        waypoint_first=np.full(n, -1, dtype=np.int64),
        route_origin=np.zeros((n, 3)),
        lookahead=full(0.0),
        mechanism=np.zeros(n, dtype=np.int8),
        weights_overall=np.ones((n, len(RULE_NAMES))),
        weights_member=np.ones((n, len(RULE_NAMES))),
        extended=full(300.0),
        evasion=full(150.0),
        expanded_interval=full(120.0),
        scripted=np.zeros(n, dtype=bool),
        scripted_rate=full(0.0),
        scripted_window=np.zeros((n, 2)),
        safety_on=np.zeros(n, dtype=bool),
    )


# --------------------------------------------------------------------------------------------------
# manoeuvre limits


def test_psi_rate_limit_turn_radius_binds():
    # g tan60 / 20 = 0.849, 3 g / 20 = 1.47, 20 / 30 = 0.667
    assert psi_rate_limit(20.0, 60.0, 3.0, 30.0) == pytest.approx(2.0 / 3.0, rel=1e-12)


def test_psi_rate_limit_roll_binds():
    # V = 50, roll 30: g tan30 / 50 = 0.113237; 3 g / 50 = 0.588; 50 / 30 = 1.667
    expected = G * math.tan(math.radians(30.0)) / 50.0
    assert expected == pytest.approx(0.113237, abs=1e-6)
    assert psi_rate_limit(50.0, 30.0, 3.0, 30.0) == pytest.approx(expected, rel=1e-12)


def test_psi_rate_limit_load_factor_binds():
    # V = 50, roll 80 (g tan80 = 55.6), n_y = 2: 2 g / 50 = 0.392 < 55.6 / 50, < 50 / 30
    assert psi_rate_limit(50.0, 80.0, 2.0, 30.0) == pytest.approx(2.0 * G / 50.0, rel=1e-12)


def test_gamma_rate_limit_values():
    # V = 20, n_z = 2.5: 1.5 g / 20 = 0.7355 > 20 / 30 = 0.667
    assert gamma_rate_limit(20.0, 2.5, 30.0) == pytest.approx(2.0 / 3.0, rel=1e-12)
    # V = 50: 1.5 g / 50 = 0.2942 < 50 / 30
    assert gamma_rate_limit(50.0, 2.5, 30.0) == pytest.approx(1.5 * G / 50.0, rel=1e-12)
    assert gamma_rate_limit(50.0, 2.5, 30.0) == pytest.approx(0.294200, abs=1e-6)
    # n_z = 1 leaves nothing beyond holding the UAV up
    assert gamma_rate_limit(20.0, 1.0, 30.0) == 0.0


def test_build_uses_the_rate_limits():
    _, params = swarmguard.build(swarmguard.load_scenario("single-swarm"))
    # defaults: V = 20, roll 60, n_y = 3, n_z = 2.5, R_min = 30, 30 deg path angle
    np.testing.assert_allclose(params.psi_rate_max, 2.0 / 3.0, rtol=1e-12)
    np.testing.assert_allclose(params.gamma_rate_max, 2.0 / 3.0, rtol=1e-12)
    np.testing.assert_allclose(params.gamma_max, math.radians(30.0), rtol=1e-12)


# --------------------------------------------------------------------------------------------------
# wrapping

WRAP_CASES = [
    (0.0, 0.0),
    (1.0, 1.0),
    (-1.0, -1.0),
    (math.pi, math.pi),
    (-math.pi, math.pi),
    (2.0 * math.pi, 0.0),
    (-2.0 * math.pi, 0.0),
    (1.5 * math.pi, -0.5 * math.pi),
    (-1.5 * math.pi, 0.5 * math.pi),
    (math.radians(358.0), math.radians(-2.0)),
]


@pytest.mark.parametrize(("a", "expected"), WRAP_CASES)
def test_wrap_angle_values(a, expected):
    out = wrap_angle(a)
    assert out.shape == ()
    assert float(out) == pytest.approx(expected, abs=1e-12)
    assert _wrap(a) == pytest.approx(expected, abs=1e-12)


def test_wrap_pi_stays_pi_and_minus_pi_becomes_pi_exactly():
    assert float(wrap_angle(np.pi)) == np.pi
    assert float(wrap_angle(-np.pi)) == np.pi
    assert _wrap(np.pi) == np.pi
    assert _wrap(-np.pi) == np.pi


@pytest.mark.parametrize("m", [3, -3, 5, -5, 101, -101])
def test_wrap_odd_multiples_of_pi_go_to_plus_pi(m):
    # m pi in floating point is within a few ulp of m pi; the result must sit at +pi, never near -pi
    a = m * np.pi
    assert float(wrap_angle(a)) == pytest.approx(np.pi, abs=1e-12)
    assert _wrap(a) == pytest.approx(np.pi, abs=1e-12)


@pytest.mark.parametrize("a", [1e3 + 0.25, -1e3 - 0.25, 1e6 + 0.5, -7.77e6, 123456.789])
def test_wrap_large_values(a):
    out = float(wrap_angle(a))
    assert -np.pi < out <= np.pi
    # same direction as the input
    assert math.cos(out) == pytest.approx(math.cos(a), abs=1e-8)
    assert math.sin(out) == pytest.approx(math.sin(a), abs=1e-8)
    # differs from the input by a whole number of turns
    turns = (a - out) / (2.0 * np.pi)
    assert turns == pytest.approx(round(turns), abs=1e-8)
    assert _wrap(a) == pytest.approx(out, abs=1e-9)


def test_wrap_angle_arrays_keep_shape():
    a = np.array([[0.0, np.pi, -np.pi], [3.5 * np.pi, -3.5 * np.pi, 7.0]])
    out = wrap_angle(a)
    assert out.shape == a.shape
    expected = np.array([[0.0, np.pi, np.pi], [-0.5 * np.pi, 0.5 * np.pi, 7.0 - 2.0 * np.pi]])
    np.testing.assert_allclose(out, expected, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.floats(min_value=-1e7, max_value=1e7, allow_nan=False))
def test_wrap_range_and_scalar_twin(a):
    out = float(wrap_angle(a))
    assert -np.pi < out <= np.pi
    assert _wrap(a) == out
    if abs(a) < 100.0:
        assert math.cos(out) == pytest.approx(math.cos(a), abs=1e-12)
        assert math.sin(out) == pytest.approx(math.sin(a), abs=1e-12)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_wrap_array_matches_scalar_twin(seed):
    rng = np.random.default_rng(seed)
    a = np.concatenate(
        [
            rng.uniform(-20.0, 20.0, 50),
            rng.integers(-9, 10, 20) * np.pi,
            rng.uniform(-1e6, 1e6, 10),
        ]
    )
    out = wrap_angle(a)
    assert np.all(out > -np.pi)
    assert np.all(out <= np.pi)
    np.testing.assert_array_equal(out, [_wrap(float(x)) for x in a])


# --------------------------------------------------------------------------------------------------
# integration step


def random_inputs(rng: np.random.Generator, n: int, dev_scale: float, gamma_max: np.ndarray):
    pos = rng.uniform(-1e4, 1e4, (n, 3))
    psi = rng.uniform(-np.pi, np.pi, n)
    gamma = rng.uniform(-1.0, 1.0, n) * gamma_max
    speed = rng.uniform(5.0, 80.0, n)
    dpsi = rng.uniform(-1.0, 1.0, n) * dev_scale
    dgamma = rng.uniform(-1.0, 1.0, n) * dev_scale
    return pos, psi, gamma, speed, dpsi, dgamma


def random_params(rng: np.random.Generator, n: int, dt: float, planar: bool, gain_scale: float):
    return make_params(
        n,
        dt=dt,
        planar=planar,
        k_psi=rng.uniform(0.0, gain_scale, n),
        k_gamma=rng.uniform(0.0, gain_scale, n),
        psi_rate_max=rng.uniform(0.01, 2.0, n),
        gamma_rate_max=rng.uniform(0.01, 2.0, n),
        gamma_max=rng.uniform(0.0, 1.4, n),
    )


step_cases = st.tuples(
    st.integers(0, 2**32 - 1),  # seed
    st.integers(1, 40),  # n
    st.floats(1e-3, 1.0),  # dt
    st.booleans(),  # planar
    st.floats(0.0, 10.0),  # deviation scale [rad]
    st.floats(0.0, 20.0),  # gain scale [1/s]
)


@settings(max_examples=60, deadline=None)
@given(step_cases)
def test_advance_matches_reference(case):
    seed, n, dt, planar, dev_scale, gain_scale = case
    rng = np.random.default_rng(seed)
    params = random_params(rng, n, dt, planar, gain_scale)
    args = random_inputs(rng, n, dev_scale, params.gamma_max)
    got = advance(*args, params)
    want = advance_reference(*args, params)
    for g, w in zip(got, want, strict=True):
        assert g.shape == w.shape
        np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(step_cases)
def test_advance_respects_the_manoeuvre_limits(case):
    seed, n, dt, planar, dev_scale, gain_scale = case
    rng = np.random.default_rng(seed)
    params = random_params(rng, n, dt, planar, gain_scale)
    args = random_inputs(rng, n, dev_scale, params.gamma_max)
    for fn in (advance, advance_reference):
        _, psi, gamma, rp, rg = fn(*args, params)
        tol = 1e-12
        assert np.all(np.abs(rp) <= params.psi_rate_max + tol)
        assert np.all(np.abs(rg) <= params.gamma_rate_max + tol)
        assert np.all(np.abs(gamma) <= params.gamma_max + tol)
        assert np.all(psi > -np.pi)
        assert np.all(psi <= np.pi)
        # the rates actually applied are the ones reported
        np.testing.assert_allclose(gamma, args[2] + rg * dt, atol=1e-12)
        np.testing.assert_allclose(
            np.cos(psi), np.cos(args[1] + rp * dt), atol=1e-9
        )  # psi advanced by rp dt
        np.testing.assert_allclose(np.sin(psi), np.sin(args[1] + rp * dt), atol=1e-9)


def test_rate_saturates_and_is_proportional_below_the_limit():
    params = make_params(4, k_psi=2.0, k_gamma=2.0, psi_rate_max=0.5, gamma_rate_max=0.4)
    dev = np.array([0.1, -0.1, 1.0, -1.0])
    z = np.zeros(4)
    pos = np.zeros((4, 3))
    for fn in (advance, advance_reference):
        _, _, _, rp, rg = fn(pos, z, z, np.full(4, 20.0), dev, dev, params)
        np.testing.assert_allclose(rp, [0.2, -0.2, 0.5, -0.5], atol=1e-15)
        np.testing.assert_allclose(rg, [0.2, -0.2, 0.4, -0.4], atol=1e-15)


def test_path_angle_hard_stop():
    # gamma near the bound, pushed further: the rate stops exactly at the bound
    params = make_params(2, dt=0.1, gamma_max=0.5, gamma_rate_max=0.4, k_gamma=10.0)
    gamma = np.array([0.49, -0.49])
    dgamma = np.array([1.0, -1.0])
    z = np.zeros(2)
    for fn in (advance, advance_reference):
        _, _, g, _, rg = fn(np.zeros((2, 3)), z, gamma, np.full(2, 20.0), z, dgamma, params)
        np.testing.assert_allclose(g, [0.5, -0.5], atol=1e-14)
        np.testing.assert_allclose(rg, [0.1, -0.1], atol=1e-12)


@pytest.mark.parametrize("fn", [advance, advance_reference])
def test_planar_has_no_vertical_motion(fn):
    n = 16
    rng = np.random.default_rng(7)
    params = make_params(n, planar=True, k_gamma=5.0, gamma_rate_max=1.0, gamma_max=1.0)
    pos = rng.uniform(-100.0, 100.0, (n, 3))
    psi = rng.uniform(-np.pi, np.pi, n)
    gamma = np.zeros(n)
    dpsi = rng.uniform(-2.0, 2.0, n)
    dgamma = rng.uniform(-2.0, 2.0, n)  # must be ignored
    new_pos, _, new_gamma, _, rg = fn(pos, psi, gamma, np.full(n, 20.0), dpsi, dgamma, params)
    np.testing.assert_array_equal(rg, 0.0)
    np.testing.assert_array_equal(new_gamma, 0.0)
    np.testing.assert_array_equal(new_pos[:, 2], pos[:, 2])
    assert np.any(new_pos[:, :2] != pos[:, :2])


@pytest.mark.parametrize("fn", [advance, advance_reference])
@pytest.mark.parametrize("planar", [False, True])
def test_straight_flight_moves_speed_dt_along_heading(fn, planar):
    n = 12
    rng = np.random.default_rng(3)
    dt = 0.05
    params = make_params(n, dt=dt, planar=planar, gamma_max=0.5)
    pos = rng.uniform(-1e3, 1e3, (n, 3))
    psi = rng.uniform(-np.pi, np.pi, n)
    gamma = np.zeros(n) if planar else rng.uniform(-0.5, 0.5, n)
    speed = rng.uniform(10.0, 50.0, n)
    z = np.zeros(n)
    new_pos, new_psi, new_gamma, rp, rg = fn(pos, psi, gamma, speed, z, z, params)
    np.testing.assert_array_equal(rp, 0.0)
    np.testing.assert_array_equal(rg, 0.0)
    np.testing.assert_array_equal(new_psi, psi)
    np.testing.assert_array_equal(new_gamma, gamma)
    heading = np.stack(
        [np.cos(gamma) * np.cos(psi), np.cos(gamma) * np.sin(psi), np.sin(gamma)], axis=1
    )
    np.testing.assert_allclose(new_pos - pos, speed[:, None] * dt * heading, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(new_pos - pos, axis=1), speed * dt, rtol=1e-9)


def test_straight_flight_hand_value():
    # heading north-east, climbing at 30 deg, 20 m/s for 0.5 s: 10 m along the line of flight
    params = make_params(1, dt=0.5, gamma_max=1.0)
    psi, gamma = np.array([np.pi / 4]), np.array([np.pi / 6])
    z = np.zeros(1)
    for fn in (advance, advance_reference):
        new_pos, *_ = fn(np.zeros((1, 3)), psi, gamma, np.array([20.0]), z, z, params)
        h = 10.0 * math.cos(np.pi / 6)
        np.testing.assert_allclose(
            new_pos[0], [h / math.sqrt(2), h / math.sqrt(2), 5.0], rtol=1e-12, atol=1e-12
        )


def test_midpoint_turn_is_second_order():
    # constant turn rate: the midpoint step flies along the chord of the circle, and the arc length
    # instead of the chord length, so it misses the circle by v dt (w dt)^2 / 24 (third order)
    omega, v, dt = 0.5, 20.0, 0.2
    params = make_params(1, dt=dt, planar=True, k_psi=1.0, psi_rate_max=10.0)
    new_pos, new_psi, *_ = advance(
        np.zeros((1, 3)), np.zeros(1), np.zeros(1), np.array([v]), np.array([omega]), np.zeros(1),
        params,
    )  # fmt: skip
    assert new_psi[0] == pytest.approx(omega * dt, abs=1e-15)
    r = v / omega
    exact = np.array([r * math.sin(omega * dt), r * (1 - math.cos(omega * dt)), 0.0])
    assert math.atan2(new_pos[0, 1], new_pos[0, 0]) == pytest.approx(omega * dt / 2, abs=1e-14)
    miss = np.linalg.norm(new_pos[0] - exact)
    assert miss == pytest.approx(v * dt * (omega * dt) ** 2 / 24, rel=1e-2)
