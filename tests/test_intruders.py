"""Intruders: the scripted turn and the waypoint paths (compiled guidance against its NumPy twin,
the limits it keeps, the path it flies in 3-D), and the scenario checks of their keys."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmguard.intruders import guided_rates, guided_rates_reference
from swarmguard.kinematics import advance, advance_reference
from swarmguard.scenario import ScenarioError, build, parse_scenario
from swarmguard.simulate import simulate, step


def _scenario(intruder: dict, planar: bool = False, duration: float = 200.0) -> dict:
    return {
        "simulation": {"planar": planar, "duration": duration},
        "swarms": [{"count": 2, "spread": 100.0, "center": [-5000.0, 0.0, 100.0]}],
        "intruders": [intruder],
    }


PATH = {
    "start": [0.0, 0.0, 100.0], "heading_deg": 90.0, "speed": 30.0, "turn_rate_deg_s": 12.0,
    "climb_rate_deg_s": 4.0, "max_path_angle_deg": 15.0,
    "waypoints": [[1500.0, 1500.0, 350.0], [3000.0, 0.0, 50.0], [1500.0, -1000.0, 100.0]],
}  # fmt: skip


def test_guidance_twins_agree_and_keep_the_limits():
    rng = np.random.default_rng(3)
    sc = parse_scenario(_scenario(PATH))
    state, params = build(sc)
    n = state.n
    pos = rng.uniform(-2000, 2000, (n, 3))
    psi = rng.uniform(-math.pi, math.pi, n)
    gamma = rng.uniform(-0.2, 0.2, n)
    target = rng.uniform(-2000, 2000, (n, 3))
    target[0] = np.nan  # a member: no target; the intruder is the last UAV
    for t in (target, np.where(np.arange(n)[:, None] == n - 1, np.nan, target)):
        a = guided_rates(pos, psi, gamma, t, params.guided, params)
        b = guided_rates_reference(pos, psi, gamma, t, params.guided, params)
        for x, y in zip(a, b, strict=True):
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-12)
            assert np.isnan(x[:-1]).all()  # members: not guided
        assert abs(a[0][-1]) <= params.psi_rate_max[-1] + 1e-15
        assert abs(a[1][-1]) <= params.gamma_rate_max[-1] + 1e-15


def test_path_angle_override_twins_agree():
    sc = parse_scenario(_scenario(PATH))
    state, params = build(sc)
    n = state.n
    rng = np.random.default_rng(0)
    dpsi, dgamma = rng.normal(size=n), rng.normal(size=n)
    over = np.full(n, np.nan)
    over_g = np.where(np.arange(n) == n - 1, 0.5, np.nan)  # past the bound: saturated
    a = advance(state.pos, state.psi, state.gamma, state.speed, dpsi, dgamma, params, over, over_g)
    b = advance_reference(
        state.pos, state.psi, state.gamma, state.speed, dpsi, dgamma, params, over, over_g
    )
    for x, y in zip(a, b, strict=True):
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-12)
    assert a[4][-1] == pytest.approx(params.gamma_rate_max[-1])
    # NaN leaves the rule command: the same as no override
    c = advance(state.pos, state.psi, state.gamma, state.speed, dpsi, dgamma, params)
    np.testing.assert_array_equal(a[4][:-1], c[4][:-1])


def test_intruder_flies_its_3d_path_within_its_limits():
    sc = parse_scenario(_scenario(PATH))
    state, params = build(sc)
    run = simulate(state, params, 4000, record_every=1)
    z = run.frames_pos[:, -1, 2]
    # it climbed toward 350 m and dived toward 50 m (each captured a turn circle early)
    assert z.max() > 280 and z.min() < 90
    gam = run.frames_gamma[:, -1]
    assert np.abs(gam).max() <= math.radians(15) + 1e-9
    dpsi = np.abs(np.angle(np.exp(1j * np.diff(run.frames_psi[:, -1]))))
    assert dpsi.max() <= math.radians(12) * 0.05 + 1e-9
    assert np.abs(np.diff(gam)).max() <= math.radians(4) * 0.05 + 1e-9
    assert run.final.waypoint[-1] == params.waypoint_last[-1] + 1  # all three captured
    # then it flies on level
    assert abs(run.final.gamma[-1]) < 1e-3
    # the compiled and the reference steps fly the same path
    s_c = s_r = state
    for _ in range(300):
        s_c, s_r = step(s_c, params), step(s_r, params, backend="reference")
    np.testing.assert_allclose(s_c.pos, s_r.pos, atol=1e-7)


def test_planar_path_and_scripted_turn_still_work():
    planar = {**PATH, "waypoints": [[w[0], w[1], 100.0] for w in PATH["waypoints"]]}
    state, params = build(parse_scenario(_scenario(planar, planar=True)))
    run = simulate(state, params, 4000, record_every=40)
    assert (run.frames_pos[:, -1, 2] == 100.0).all()
    assert run.final.waypoint[-1] == params.waypoint_last[-1] + 1
    turn = {"start": [0.0, 0.0, 100.0], "turn_rate_deg_s": 6.0, "turn_start": 1.0, "turn_end": 3.0}
    state, params = build(parse_scenario(_scenario(turn, planar=True, duration=5.0)))
    assert not params.guided.any()
    run = simulate(state, params, 100)
    # 2 s at 6 deg/s, give or take the step the window edge falls in (t accumulates dt)
    assert run.final.psi[-1] == pytest.approx(
        math.radians(12.0), abs=math.radians(6.0) * 0.05 * 1.5
    )


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"turn_rate_deg_s": 0.0}, "intruders[0].turn_rate_deg_s"),
        ({"turn_end": 5.0}, "intruders[0].turn_end"),
        ({"climb_rate_deg_s": 0.0}, "intruders[0].climb_rate_deg_s"),
    ],
)
def test_bad_path_keys_are_refused(change, key):
    with pytest.raises(ScenarioError, match=key.replace("[", r"\[").replace("]", r"\]")):
        parse_scenario(_scenario({**PATH, **change}))


def test_planar_path_must_stay_level():
    with pytest.raises(ScenarioError, match=r"intruders\[0\]\.waypoints\[0\].*planar"):
        parse_scenario(_scenario(PATH, planar=True))


def test_capture_radius_default_clears_the_turn_circle():
    sc = parse_scenario(_scenario(PATH))
    r = 30.0 / math.radians(12.0)
    assert sc.intruders[0].capture == pytest.approx(2 * r)
    assert parse_scenario(_scenario({**PATH, "capture_radius": 80.0})).intruders[0].capture == 80
