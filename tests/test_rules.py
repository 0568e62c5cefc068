"""The five flight rules (hand geometry, compiled vs NumPy twin) and the weighted blend."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmguard.kinematics import wrap_angle
from swarmguard.neighbors import OTHER, SAME, knn
from swarmguard.rules import RULE_NAMES, RULES, Sense, blend, blend_reference, rule
from swarmguard.rules.following import draw_partners
from swarmguard.state import velocity

BY_NAME = {r.name: r for r in RULES}
IMPLS = ["fn", "reference"]


def run(name: str, impl: str, sense: Sense):
    r = BY_NAME[name]
    return (r.fn if impl == "fn" else r.reference)(sense)


def make_sense(
    pos,
    *,
    psi=None,
    gamma=None,
    swarm=None,
    k: int = 12,
    detection=500.0,
    target=None,
    partner=None,
    min_interval=60.0,
    collision_radius=5.0,
    evasion=150.0,
    gamma_max=0.5,
    common=False,
    speed=20.0,
) -> Sense:
    pos = np.ascontiguousarray(pos, dtype=float)
    n = pos.shape[0]

    def full(v, dtype=float):
        return np.ascontiguousarray(np.broadcast_to(np.asarray(v, dtype=dtype), (n,)))

    psi = full(0.0 if psi is None else psi)
    gamma = full(0.0 if gamma is None else gamma)
    swarm = full(0 if swarm is None else swarm, np.int64)
    detection = full(detection)
    if target is None:
        target = np.full((n, 3), np.nan)
    target = np.ascontiguousarray(np.broadcast_to(np.asarray(target, dtype=float), (n, 3)))
    partner = full(-1 if partner is None else partner, np.int64)
    evasion = full(evasion)
    threats = knn(pos, swarm, detection, k, OTHER)
    return Sense(
        pos=pos,
        vel=velocity(psi, gamma),
        psi=psi,
        gamma=gamma,
        swarm=swarm,
        mates=knn(pos, swarm, detection, k, SAME),
        target=target,
        partner=partner,
        min_interval=full(min_interval),
        collision_radius=full(collision_radius),
        speed=full(speed),
        threats=threats,
        common=full(common, bool),
        evasion_distance=evasion,
        gamma_max=full(gamma_max),
    )


def test_rule_table():
    assert RULE_NAMES == ("cohesion", "following", "homing", "dispersion", "alliance", "evasion")
    for r in RULES:
        assert rule(r.name) is r
        assert r.fn is not r.reference
    with pytest.raises(KeyError):
        rule("nope")


# --------------------------------------------------------------------------------------------------
# cohesion


@pytest.mark.parametrize("impl", IMPLS)
def test_cohesion_toward_centroid(impl):
    s = make_sense([[0.0, 0.0, 0.0], [100.0, 0.0, 0.0], [0.0, 100.0, 0.0]], psi=1.0)
    out = run("cohesion", impl, s)
    assert out.active.tolist() == [True, True, True]
    assert out.psi[0] == pytest.approx(math.pi / 4, abs=1e-12)
    assert out.gamma[0] == pytest.approx(0.0, abs=1e-12)
    # UAV 1 at (100, 0): centroid of the others (0, 50) -> direction (-100, 50)
    assert out.psi[1] == pytest.approx(math.atan2(50.0, -100.0), abs=1e-12)
    # UAV 2 at (0, 100): centroid (50, 0) -> direction (50, -100)
    assert out.psi[2] == pytest.approx(math.atan2(-100.0, 50.0), abs=1e-12)
    assert out.gain is None


@pytest.mark.parametrize("impl", IMPLS)
def test_cohesion_climbs_toward_a_mate_above(impl):
    s = make_sense([[0.0, 0.0, 0.0], [100.0, 0.0, 100.0]])
    out = run("cohesion", impl, s)
    assert out.gamma[0] > 0
    assert out.gamma[0] == pytest.approx(math.pi / 4, abs=1e-12)
    assert out.psi[0] == pytest.approx(0.0, abs=1e-12)
    assert out.gamma[1] == pytest.approx(-math.pi / 4, abs=1e-12)
    assert out.psi[1] == pytest.approx(math.pi, abs=1e-12)


@pytest.mark.parametrize("impl", IMPLS)
def test_cohesion_only_counts_mates_in_range_and_in_swarm(impl):
    pos = [[0.0, 0.0, 0.0], [0.0, 100.0, 0.0], [100.0, 0.0, 0.0], [0.0, -900.0, 0.0]]
    # UAV 2 is another swarm, UAV 3 is beyond the detection distance
    s = make_sense(pos, swarm=[0, 0, 1, 0], detection=500.0)
    out = run("cohesion", impl, s)
    assert out.active[0]
    assert out.psi[0] == pytest.approx(math.pi / 2, abs=1e-12)


@pytest.mark.parametrize("name", ["cohesion", "following", "alliance", "dispersion", "homing"])
@pytest.mark.parametrize("impl", IMPLS)
def test_nothing_sensed_is_inactive_and_keeps_the_current_angles(name, impl):
    # one UAV alone, no target and no partner; and two UAVs out of each other's range
    for pos in ([[5.0, 6.0, 7.0]], [[0.0, 0.0, 0.0], [1000.0, 0.0, 0.0]]):
        n = len(pos)
        psi, gamma = np.full(n, 0.7), np.full(n, -0.2)
        out = run(name, impl, make_sense(pos, psi=psi, gamma=gamma, detection=500.0))
        assert not out.active.any()
        np.testing.assert_array_equal(out.psi, psi)
        np.testing.assert_array_equal(out.gamma, gamma)


# --------------------------------------------------------------------------------------------------
# following


@pytest.mark.parametrize("impl", IMPLS)
def test_following_bisects_nearest_and_partner(impl):
    # nearest mate at 100 m east, partner 300 m north: unit lines of sight sum to (1, 1, 0)
    pos = [[0.0, 0.0, 0.0], [100.0, 0.0, 0.0], [0.0, 300.0, 0.0]]
    s = make_sense(pos, partner=[2, 0, 0])
    out = run("following", impl, s)
    assert out.active[0]
    assert out.psi[0] == pytest.approx(math.pi / 4, abs=1e-12)
    assert out.gamma[0] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("impl", IMPLS)
def test_following_bisector_in_3d(impl):
    # nearest straight up, partner due east (far): bisector climbs at 45 deg
    pos = [[0.0, 0.0, 0.0], [0.0, 0.0, 50.0], [400.0, 0.0, 0.0]]
    out = run("following", impl, make_sense(pos, partner=[2, 0, 0]))
    assert out.psi[0] == pytest.approx(0.0, abs=1e-12)
    assert out.gamma[0] == pytest.approx(math.pi / 4, abs=1e-12)


@pytest.mark.parametrize("impl", IMPLS)
def test_following_partner_is_nearest(impl):
    pos = [[0.0, 0.0, 0.0], [-30.0, -30.0, 0.0], [200.0, 0.0, 0.0]]
    out = run("following", impl, make_sense(pos, partner=[1, 0, 0]))
    assert out.psi[0] == pytest.approx(-3 * math.pi / 4, abs=1e-12)


@pytest.mark.parametrize("impl", IMPLS)
def test_following_partner_only(impl):
    # the partner is beyond the detection distance and nobody is sensed: steer to the partner
    pos = [[0.0, 0.0, 0.0], [0.0, 1000.0, 0.0]]
    out = run("following", impl, make_sense(pos, partner=[1, -1], detection=500.0))
    assert out.active.tolist() == [True, False]
    assert out.psi[0] == pytest.approx(math.pi / 2, abs=1e-12)


@pytest.mark.parametrize("impl", IMPLS)
def test_following_nearest_only_and_self_partner_ignored(impl):
    pos = [[0.0, 0.0, 0.0], [0.0, -100.0, 0.0]]
    out = run("following", impl, make_sense(pos, partner=[0, -1]))  # partner = self is ignored
    assert out.active.tolist() == [True, True]
    assert out.psi[0] == pytest.approx(-math.pi / 2, abs=1e-12)
    assert out.psi[1] == pytest.approx(math.pi / 2, abs=1e-12)


@pytest.mark.parametrize("impl", IMPLS)
def test_following_opposite_members_cancel(impl):
    # nearest east, partner west at another range: the unit vectors cancel -> inactive
    pos = [[0.0, 0.0, 0.0], [100.0, 0.0, 0.0], [-300.0, 0.0, 0.0]]
    out = run("following", impl, make_sense(pos, psi=0.3, partner=[2, 0, 0]))
    assert not out.active[0]
    assert out.psi[0] == 0.3


# --------------------------------------------------------------------------------------------------
# homing


@pytest.mark.parametrize("impl", IMPLS)
def test_homing_toward_target(impl):
    pos = [[0.0, 0.0, 0.0], [10.0, 10.0, 0.0], [1.0, 2.0, 3.0]]
    target = [[100.0, 100.0, 100.0 * math.sqrt(2.0)], [10.0, -90.0, 0.0], [np.nan] * 3]
    s = make_sense(pos, psi=0.5, gamma=0.1, target=target, detection=1.0)
    out = run("homing", impl, s)
    assert out.active.tolist() == [True, True, False]
    assert out.psi[0] == pytest.approx(math.pi / 4, abs=1e-12)
    assert out.gamma[0] == pytest.approx(math.pi / 4, abs=1e-12)
    assert out.psi[1] == pytest.approx(-math.pi / 2, abs=1e-12)
    assert out.gamma[1] == pytest.approx(0.0, abs=1e-12)
    # NaN target: inactive, current angles
    assert out.psi[2] == 0.5
    assert out.gamma[2] == 0.1


@pytest.mark.parametrize("impl", IMPLS)
def test_homing_at_the_target_is_inactive(impl):
    out = run("homing", impl, make_sense([[1.0, 2.0, 3.0]], psi=0.4, target=[[1.0, 2.0, 3.0]]))
    assert not out.active[0]
    assert out.psi[0] == 0.4


# --------------------------------------------------------------------------------------------------
# dispersion


@pytest.mark.parametrize("impl", IMPLS)
def test_dispersion_away_from_close_mates_weighted_by_urgency(impl):
    # all fly east (no relative motion): close mates at 20 m east and 30 m north; a third at 200 m
    # is beyond the 60 m interval
    pos = [[0.0, 0.0, 0.0], [20.0, 0.0, 0.0], [0.0, 30.0, 0.0], [200.0, 0.0, 0.0]]
    s = make_sense(pos, min_interval=60.0, collision_radius=5.0)
    out = run("dispersion", impl, s)
    assert out.active[0]
    # urgencies (d_min - d) / (d - R_c): 40 / 15 east, 30 / 25 north; fly along minus their sum
    a_east, a_north = 40.0 / 15.0, 30.0 / 25.0
    assert out.psi[0] == pytest.approx(math.atan2(-a_north, -a_east), abs=1e-12)
    assert out.gamma[0] == pytest.approx(0.0, abs=1e-12)
    # the situational gain is the length of the sum
    assert out.gain[0] == pytest.approx(math.hypot(a_east, a_north), rel=1e-12)
    # UAV 3 has no mate within 60 m
    assert not out.active[3]
    assert out.gain[3] == 1.0


@pytest.mark.parametrize("impl", IMPLS)
def test_dispersion_vertical(impl):
    pos = [[0.0, 0.0, 0.0], [0.0, 0.0, 40.0]]
    out = run("dispersion", impl, make_sense(pos))
    assert out.gamma[0] == pytest.approx(-math.pi / 2, abs=1e-12)
    assert out.gamma[1] == pytest.approx(math.pi / 2, abs=1e-12)


@pytest.mark.parametrize("impl", IMPLS)
def test_dispersion_inactive_beyond_min_interval(impl):
    pos = [[0.0, 0.0, 0.0], [60.0, 0.0, 0.0], [0.0, 80.0, 0.0]]  # exactly at d_min does not count
    out = run("dispersion", impl, make_sense(pos, psi=0.2, gamma=0.05, min_interval=60.0))
    assert not out.active.any()
    np.testing.assert_array_equal(out.psi, 0.2)
    np.testing.assert_array_equal(out.gamma, 0.05)


@pytest.mark.parametrize("impl", IMPLS)
def test_dispersion_counts_a_closing_mate_before_it_is_inside_the_interval(impl):
    # head-on at 100 m, 10 m lateral offset, closing at 40 m/s: within tau = 60 / 20 = 3 s the pair
    # passes at 10 m, so both turn away from the miss vector (each to its own right)
    pos = [[0.0, 0.0, 0.0], [100.0, 10.0, 0.0]]
    out = run("dispersion", impl, make_sense(pos, psi=[0.0, math.pi]))
    assert out.active.all()
    assert out.psi[0] == pytest.approx(-math.pi / 2, abs=1e-12)
    assert out.psi[1] == pytest.approx(math.pi / 2, abs=1e-12)
    assert out.gain == pytest.approx([(60.0 - 10.0) / (10.0 - 5.0)] * 2, rel=1e-12)
    # the same mate flying parallel, or receding, is 100 m away: nothing to do
    for psi1 in (0.0, 0.5):
        out = run("dispersion", impl, make_sense(pos, psi=[0.0, psi1]))
        assert not out.active.any()
    # head-on at 200 m: the closest approach lies beyond tau (at 3 s the pair is still 80 m apart)
    out = run(
        "dispersion", impl, make_sense([[0.0, 0.0, 0.0], [200.0, 0.0, 0.0]], psi=[0, math.pi])
    )
    assert not out.active.any()


@pytest.mark.parametrize("impl", IMPLS)
def test_dispersion_head_on_flies_away_from_the_mate(impl):
    # dead ahead, closing: the predicted miss is zero, so away from where the mate is now
    pos = [[0.0, 0.0, 0.0], [50.0, 0.0, 0.0]]
    out = run("dispersion", impl, make_sense(pos, psi=[0.0, math.pi]))
    assert out.active.all()
    assert abs(out.psi[0]) == pytest.approx(math.pi, abs=1e-12)
    assert out.psi[1] == pytest.approx(0.0, abs=1e-12)
    assert (out.gain == 1e6).all()  # predicted inside the collision radius


@pytest.mark.parametrize("impl", IMPLS)
def test_dispersion_gain_grows_without_bound_toward_the_collision_radius(impl):
    gains = []
    for d in (50.0, 32.5, 10.0, 5.5, 5.01):
        out = run("dispersion", impl, make_sense([[0.0, 0.0, 0.0], [d, 0.0, 0.0]]))
        gains.append(out.gain[0])
        assert out.gain[0] == pytest.approx((60.0 - d) / (d - 5.0), rel=1e-9)
    assert np.all(np.diff(gains) > 0)
    assert gains[1] == pytest.approx(1.0)  # half-way: the seed's constant weight
    out = run("dispersion", impl, make_sense([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]]))
    assert out.gain[0] == 1e6


@pytest.mark.parametrize("impl", IMPLS)
def test_dispersion_even_squeeze_does_not_throw_the_middle_member(impl):
    # the middle member's pushes cancel: it keeps its heading; the outer two fly outwards
    pos = [[-20.0, 0.0, 0.0], [0.0, 0.0, 0.0], [20.0, 0.0, 0.0]]
    out = run("dispersion", impl, make_sense(pos, psi=0.3))
    np.testing.assert_array_equal(out.active, [True, False, True])
    assert out.psi[1] == 0.3
    assert abs(out.psi[0]) == pytest.approx(math.pi, abs=1e-12)
    assert out.psi[2] == pytest.approx(0.0, abs=1e-12)


# --------------------------------------------------------------------------------------------------
# alliance


@pytest.mark.parametrize("impl", IMPLS)
def test_alliance_mean_direction(impl):
    # mates fly east and north; UAV 0's own heading (west) does not enter its desired direction
    pos = [[0.0, 0.0, 0.0], [50.0, 0.0, 0.0], [0.0, 50.0, 0.0]]
    out = run("alliance", impl, make_sense(pos, psi=[math.pi, 0.0, math.pi / 2]))
    assert out.active[0]
    assert out.psi[0] == pytest.approx(math.pi / 4, abs=1e-12)
    assert out.gamma[0] == pytest.approx(0.0, abs=1e-12)
    # UAV 1 sees west and north
    assert out.psi[1] == pytest.approx(3 * math.pi / 4, abs=1e-12)


@pytest.mark.parametrize("impl", IMPLS)
def test_alliance_mean_path_angle(impl):
    pos = [[0.0, 0.0, 0.0], [50.0, 0.0, 0.0], [0.0, 50.0, 0.0]]
    out = run("alliance", impl, make_sense(pos, psi=0.0, gamma=[0.0, 0.2, 0.4]))
    assert out.psi[0] == pytest.approx(0.0, abs=1e-12)
    assert out.gamma[0] == pytest.approx(0.3, abs=1e-12)  # the bisector of two unit vectors


@pytest.mark.parametrize("impl", IMPLS)
def test_alliance_opposite_mates_cancel(impl):
    pos = [[0.0, 0.0, 0.0], [50.0, 0.0, 0.0], [0.0, 50.0, 0.0]]
    out = run("alliance", impl, make_sense(pos, psi=[1.0, 0.0, math.pi]))
    assert not out.active[0]
    assert out.psi[0] == 1.0


# --------------------------------------------------------------------------------------------------
# compiled vs reference on random states


def random_sense(seed: int, n: int, k: int, n_swarms: int, planar: bool, scale: float) -> Sense:
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-scale, scale, (n, 3))
    if planar:
        pos[:, 2] = 100.0
    if n > 3:
        pos[1] = pos[0]  # coincident pair (zero-length directions)
        pos[2] = pos[0] + rng.normal(0.0, 2.0, 3)  # inside the collision radius
    swarm = rng.integers(0, n_swarms, n)
    psi = rng.uniform(-np.pi, np.pi, n)
    gamma = np.zeros(n) if planar else rng.uniform(-0.6, 0.6, n)
    target = rng.uniform(-scale, scale, (n, 3))
    target[rng.random(n) < 0.3] = np.nan
    if n > 4:
        target[3] = pos[3]  # at the target
    partner = draw_partners(swarm, seed, 1)
    partner[rng.random(n) < 0.1] = -1
    rc = rng.uniform(1.0, 10.0, n)
    s = make_sense(
        pos,
        psi=psi,
        gamma=gamma,
        swarm=swarm,
        k=k,
        detection=rng.uniform(0.2, 1.0, n) * scale,
        target=target,
        partner=partner,
        min_interval=rc + rng.uniform(0.0, 0.3, n) * scale,
        collision_radius=rc,
        evasion=rc + rng.uniform(0.0, 0.6, n) * scale,
        common=rng.random(n) < 0.3,
    )
    return s


@pytest.mark.parametrize("name", RULE_NAMES)
@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 120),
    k=st.integers(1, 16),
    n_swarms=st.integers(1, 3),
    planar=st.booleans(),
    scale=st.sampled_from([50.0, 300.0, 2000.0]),
)
def test_compiled_matches_reference(name, seed, n, k, n_swarms, planar, scale):
    s = random_sense(seed, n, k, n_swarms, planar, scale)
    a = BY_NAME[name].fn(s)
    b = BY_NAME[name].reference(s)
    for out in (a, b):
        assert out.psi.shape == out.gamma.shape == out.active.shape == (n,)
        assert out.active.dtype == np.bool_
    np.testing.assert_array_equal(a.active, b.active)
    np.testing.assert_allclose(wrap_angle(a.psi - b.psi), 0.0, atol=1e-9)
    np.testing.assert_allclose(a.gamma, b.gamma, atol=1e-9)
    # inactive: both keep the current angles exactly
    np.testing.assert_array_equal(a.psi[~a.active], s.psi[~a.active])
    np.testing.assert_array_equal(b.gamma[~b.active], s.gamma[~b.active])
    assert (a.gain is None) == (b.gain is None)
    if a.gain is not None:
        np.testing.assert_allclose(a.gain, b.gain, rtol=1e-9)


# --------------------------------------------------------------------------------------------------
# blend


def blend_one(psi_k, gamma_k, active_k, weights, psi, gamma, gain_k=None, held=None, evading=-1):
    """Blend for one UAV with R rules given as 1-D lists (``held``: the UAV holds)."""
    r = len(psi_k)
    args = (
        np.asarray(psi_k, dtype=float).reshape(r, 1),
        np.asarray(gamma_k, dtype=float).reshape(r, 1),
        np.asarray(active_k, dtype=bool).reshape(r, 1),
        np.ones((r, 1)) if gain_k is None else np.asarray(gain_k, dtype=float).reshape(r, 1),
        np.asarray(weights, dtype=float).reshape(1, r),
        np.array([psi], dtype=float),
        np.array([gamma], dtype=float),
    )
    out = []
    hold = None if held is None else np.array([held])
    for fn in (blend, blend_reference):
        dpsi, dgamma = fn(*args, hold, evading)
        out.append((float(dpsi[0]), float(dgamma[0])))
    return out


def test_blend_hand_case():
    # two active rules, weights 1 and 3, deviations +0.4 and -0.4: 0.4 (1 - 3) / 4 = -0.2
    for dpsi, dgamma in blend_one([0.9, 0.1], [0.4, -0.4], [True, True], [1.0, 3.0], 0.5, 0.0):
        assert dpsi == pytest.approx(-0.2, abs=1e-12)
        assert dgamma == pytest.approx(-0.2, abs=1e-12)


def test_blend_ignores_inactive_rules():
    # the inactive rule has a large weight and a large deviation, yet contributes nothing
    for dpsi, dgamma in blend_one(
        [0.9, 0.1, -2.0], [0.4, -0.4, 1.0], [True, True, False], [1.0, 3.0, 100.0], 0.5, 0.0
    ):
        assert dpsi == pytest.approx(-0.2, abs=1e-12)
        assert dgamma == pytest.approx(-0.2, abs=1e-12)


def test_blend_gain_scales_the_weight():
    # gain 3 on the first rule makes the weights effectively 3 and 3: deviations cancel
    for dpsi, _ in blend_one(
        [0.9, 0.1], [0.0, 0.0], [True, True], [1.0, 3.0], 0.5, 0.0, gain_k=[3.0, 1.0]
    ):
        assert dpsi == pytest.approx(0.0, abs=1e-12)


def test_blend_wraps_the_heading_deviation():
    desired, current = math.radians(179.0), math.radians(-179.0)
    for dpsi, dgamma in blend_one([desired], [0.0], [True], [1.0], current, 0.0):
        assert dpsi == pytest.approx(math.radians(-2.0), abs=1e-12)
        assert dgamma == 0.0
    for dpsi, _ in blend_one([current], [0.0], [True], [1.0], desired, 0.0):
        assert dpsi == pytest.approx(math.radians(2.0), abs=1e-12)


def test_blend_nothing_active_or_zero_weight_flies_straight():
    for dpsi, dgamma in blend_one([1.0, -1.0], [0.3, 0.2], [False, False], [1.0, 2.0], 0.0, 0.1):
        assert (dpsi, dgamma) == (0.0, 0.0)
    for dpsi, dgamma in blend_one([1.0, -1.0], [0.3, 0.2], [True, False], [0.0, 2.0], 0.0, 0.1):
        assert (dpsi, dgamma) == (0.0, 0.0)


def test_blend_single_rule_gives_its_full_deviation():
    for dpsi, dgamma in blend_one([1.2], [0.3], [True], [0.25], 0.2, -0.1):
        assert dpsi == pytest.approx(1.0, abs=1e-12)
        assert dgamma == pytest.approx(0.4, abs=1e-12)


def test_blend_at_a_hold_does_not_average_an_about_turn_against_a_side_push():
    # homing at +170 deg (the hold point behind), dispersion at -100 deg (weight 1.75): eq. (8)
    # averages them to about 0 (straight on, away from both); a UAV that holds turns the way
    # the two lean together (their resultant is at -129.8 deg), homing read as -190 deg
    d = [math.radians(170.0), math.radians(-100.0)]
    seed = (170.0 - 1.75 * 100.0) / 2.75
    moved = (-190.0 - 1.75 * 100.0) / 2.75
    for held, want in ((None, seed), (False, seed), (True, moved)):
        for dpsi, _ in blend_one(d, [0, 0], [True, True], [1.0, 1.75], 0.0, 0.0, held=held):
            assert math.degrees(dpsi) == pytest.approx(want, abs=1e-9)
    # ... but not with a threat to evade (row 1 the evasion rule: its turn way is its own)
    for dpsi, _ in blend_one(d, [0, 0], [True, True], [1.0, 1.75], 0.0, 0.0, held=True, evading=1):
        assert math.degrees(dpsi) == pytest.approx(seed, abs=1e-9)
    # ... nor where the rules nearly cancel (a weak resultant: the seed's cut decides)
    d3 = [math.radians(178.0), 0.0, math.radians(90.0), math.radians(-90.0)]
    w3 = [1.0, 1.0, 0.5, 0.5]
    for (a, _), (b, _) in zip(
        blend_one(d3, [0] * 4, [True] * 4, w3, 0.0, 0.0, held=True),
        blend_one(d3, [0] * 4, [True] * 4, w3, 0.0, 0.0),
        strict=True,
    ):
        assert a == b == pytest.approx(math.radians(178.0 / 3.0), abs=1e-12)
    # every deviation within 90 deg: eq. (8) whether held or not
    d4 = [math.radians(80.0), math.radians(-85.0)]
    for (a, _), (b, _) in zip(
        blend_one(d4, [0, 0], [True, True], [1.0, 3.0], 0.0, 0.0, held=True),
        blend_one(d4, [0, 0], [True, True], [1.0, 3.0], 0.0, 0.0),
        strict=True,
    ):
        assert a == b


def test_a_holding_pair_abreast_comes_back_to_its_hold_point():
    # two members flying abreast away from their hold point, which lies behind and between
    # them: each has homing behind on the side of its mate and dispersion pushing it the other
    # way; under eq. (8) alone they flew straight out together (2.1 km in 120 s, issue 11)
    import dataclasses

    from swarmguard import build
    from swarmguard.scenario import parse_scenario
    from swarmguard.simulate import step

    swarm = {"count": 2, "center": [0.0, 0.0, 100.0], "waypoints": [[0.0, 0.0, 100.0]],
             "hold": True, "weights": {"alliance": 0.0, "cohesion": 0.1}}  # fmt: skip
    state, params = build(parse_scenario({"simulation": {"duration": 120.0}, "swarms": [swarm]}))
    state = dataclasses.replace(
        state, pos=np.array([[150.0, 5.0, 100.0], [150.0, -5.0, 100.0]]), psi=np.zeros(2),
        gamma=np.zeros(2), waypoint=params.waypoint_last + 1,
    )  # fmt: skip
    far = []
    for _ in range(2400):
        state = step(state, params)
        far.append(float(np.linalg.norm(state.pos[:, :2], axis=1).max()))
    assert max(far) < 1000.0  # it loiters out to about 700 m ...
    assert min(far[600:]) < 200.0  # ... and comes back over the hold point


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 80),
    r=st.integers(1, 7),
    p_active=st.floats(0.0, 1.0),
)
def test_blend_matches_reference(seed, n, r, p_active):
    rng = np.random.default_rng(seed)
    psi_k = rng.uniform(-np.pi, np.pi, (r, n))
    gamma_k = rng.uniform(-1.2, 1.2, (r, n))
    active_k = rng.random((r, n)) < p_active
    gain_k = np.where(rng.random((r, n)) < 0.2, rng.uniform(1.0, 1e6, (r, n)), 1.0)
    weights = np.where(rng.random((n, r)) < 0.2, 0.0, rng.uniform(0.0, 10.0, (n, r)))
    psi = rng.uniform(-np.pi, np.pi, n)
    gamma = rng.uniform(-1.2, 1.2, n)
    held = rng.random(n) < 0.5
    evading = int(rng.integers(-1, r))
    args = (psi_k, gamma_k, active_k, gain_k, weights, psi, gamma, held, evading)
    dpsi, dgamma = blend(*args)
    rpsi, rgamma = blend_reference(*args)
    np.testing.assert_allclose(dpsi, rpsi, atol=1e-9)
    np.testing.assert_allclose(dgamma, rgamma, atol=1e-9)
    # a weighted mean of wrapped deviations stays within (-pi, pi]
    assert np.all(np.abs(dpsi) <= np.pi + 1e-12)
    none = ~(active_k & (weights.T * gain_k > 0)).any(axis=0)
    np.testing.assert_array_equal(dpsi[none], 0.0)
    np.testing.assert_array_equal(dgamma[none], 0.0)
