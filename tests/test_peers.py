"""The peer methods against their reference behaviour on hand geometry: ORCA's reciprocal
sidestep, MVP's prescribed displacement, the CBF's barrier and its QP against an exact oracle."""

from __future__ import annotations

import numpy as np
import pytest

from swarmguard import build, simulate, step
from swarmguard.conflicts import cpa
from swarmguard.controllers import from_scenario, make_controller
from swarmguard.controllers.cbf import _interval, constraints, filter_reference
from swarmguard.controllers.heading import heading_rate
from swarmguard.controllers.mvp import mvp_displacement
from swarmguard.neighbors import mates_and_threats
from swarmguard.scenario import ScenarioError, parse_scenario
from swarmguard.scenario.schema import PeersConfig


def pair(controller: str, a, b, heading_a: float, heading_b: float, duration=25.0, **peers):
    """Two single-UAV swarms at ``a`` and ``b`` [x, y] flying their headings [deg] to far
    waypoints straight ahead."""

    def uav(name, p, h):
        far = [p[0] + 5000 * np.cos(np.radians(h)), p[1] + 5000 * np.sin(np.radians(h)), 100.0]
        return {"name": name, "count": 1, "center": [p[0], p[1], 100.0], "spread": 0.0,
                "heading_deg": h, "waypoints": [far], "mechanism": "none"}  # fmt: skip

    raw = {
        "name": "pair", "controller": controller,
        "simulation": {"duration": duration, "dt": 0.05, "planar": True},
        "swarms": [uav("a", a, heading_a), uav("b", b, heading_b)], "peers": peers,
    }  # fmt: skip
    return parse_scenario(raw)


def fly(sc):
    state, params = build(sc)
    ctrl = from_scenario(sc, state, params)
    frames = [state.pos.copy()]
    for _ in range(round(sc.simulation.duration / sc.simulation.dt)):
        state = step(state, params, controller=ctrl)
        frames.append(state.pos.copy())
    return np.asarray(frames), ctrl


def test_peer_controllers_are_selectable_and_planar():
    sc = pair("orca", (-200, 0), (200, 0), 0, 180)
    assert sc.model_dump()["controller"] == "orca" and "peers" not in sc.model_dump()
    state, params = build(sc)
    for name in ("orca", "mvp", "cbf"):
        ctrl = make_controller(name, sc, params, state)
        assert ctrl.name == name and ctrl.uses_rules
    with pytest.raises(ScenarioError, match="controller"):
        parse_scenario({**sc.model_dump(), "simulation": {"planar": False}})


def test_orca_head_on_pair_sidesteps_reciprocally_to_the_right():
    frames, ctrl = fly(pair("orca", (-200, 0), (200, 0), 0, 180))
    d = np.linalg.norm(frames[:, 0, :2] - frames[:, 1, :2], axis=1)
    k = int(np.argmin(d))
    ya, yb = frames[k, 0, 1], frames[k, 1, 1]
    # a flies east and b west: each steps to its own right (a to -y, b to +y), mirror images
    assert ya < -2.0 and yb > 2.0
    assert ya == pytest.approx(-yb, abs=0.05 * abs(yb))
    # ORCA keeps them about two radii apart (the heading loop's lag costs a little)
    assert d.min() > 0.8 * ctrl.settings.separation
    assert ctrl.summary()["slowed_uav_steps"] >= 0


def test_mvp_displacement_is_the_prescribed_one_and_resolves_the_conflict():
    dp, dv = np.array([[200.0, 10.0]]), np.array([[-40.0, 0.0]])
    t, d = cpa(dp, dv)
    assert d[0] == pytest.approx(10.0)
    r = 21.0
    got = mvp_displacement(dp, dv, t, r)
    # (R / e - dcpa) along the miss vector, over tcpa, e = cos(asin(R/|d|) - asin(dcpa/|d|))
    dist = np.hypot(200.0, 10.0)
    e = np.cos(np.arcsin(r / dist) - np.arcsin(10.0 / dist))
    np.testing.assert_allclose(got, [[0.0, (r / e - 10.0) / 5.0]], rtol=1e-12)
    # one UAV flying v - dv alone opens the miss distance to exactly R (tangent to the zone)
    assert cpa(dp, dv + got)[1][0] == pytest.approx(r, rel=1e-9)


def test_mvp_controller_flies_the_heading_of_the_displaced_velocity():
    sc = pair("mvp", (-100, 0), (100, 5), 0, 180)
    state, params = build(sc)
    ctrl = from_scenario(sc, state, params)
    mates, threats = mates_and_threats(state.pos, state.swarm, params.detection, 4)
    rate = ctrl.command(state, params, None, mates, threats, nominal=np.zeros(2))
    s = PeersConfig()
    vel = state.speed[:, None] * np.stack([np.cos(state.psi), np.sin(state.psi)], axis=1)
    dp = state.pos[1, :2] - state.pos[0, :2]
    dv = vel[1] - vel[0]
    t, _ = cpa(dp[None], dv[None])
    disp = mvp_displacement(dp[None], dv[None], t, s.mvp_margin * s.separation)[0]
    want = np.arctan2(*(vel[0] - disp)[::-1])
    expect = heading_rate(
        state.psi[:1], np.array([want]), params.k_psi[:1], params.psi_rate_max[:1]
    )
    assert rate[0] == pytest.approx(expect[0]) and rate[0] < 0  # a turns right, away from b
    assert ctrl.summary()["pair_conflicts"] == 2
    # without a conflict it is exactly the rules' command
    far = pair("mvp", (-100, 0), (100, 300), 0, 180)
    state, params = build(far)
    ctrl = from_scenario(far, state, params)
    mates, threats = mates_and_threats(state.pos, state.swarm, params.detection, 4)
    nominal = np.array([0.1, -0.2])
    got = ctrl.command(state, params, None, mates, threats, nominal=nominal)
    np.testing.assert_allclose(got, np.clip(params.k_psi * nominal, -1, 1))


def test_cbf_qp_by_osqp_matches_the_exact_oracle():
    sc = pair("cbf", (-100, 0), (100, 0), 0, 180)
    state, params = build(sc)
    ctrl = from_scenario(sc, state, params)
    rng = np.random.default_rng(5)
    feasible = infeasible = 0
    for _ in range(150):
        m = int(rng.integers(1, 6))
        g, b = rng.normal(size=m) * 100.0, rng.normal(size=m) * 30.0
        u_nom, rmax = float(rng.normal()), 0.7
        u, ok = ctrl._solve_one(u_nom, rmax, g, b)
        want, want_ok = filter_reference(
            np.array([u_nom]), np.array([rmax]), g, b, np.zeros(m, np.int64)
        )
        assert ok == bool(want_ok[0])
        if ok:
            feasible += 1
            assert u == pytest.approx(want[0], abs=1e-5)
            lo, hi = _interval(g, b, rmax)
            assert lo - 1e-6 <= u <= hi + 1e-6
        else:
            infeasible += 1
            assert u == pytest.approx(want[0], abs=1e-3)
    assert feasible > 20 and infeasible > 20  # both branches were exercised


def test_cbf_barrier_never_negative_while_every_qp_is_feasible():
    # a 90-degree crossing set to meet at the origin, every pair within cbf_range: both barriers
    # start >= 0 and stay enforced
    sc = pair("cbf", (-300, 0), (0, -300), 0, 90, duration=30.0, cbf_range=1000.0)
    state, params = build(sc)
    ctrl = from_scenario(sc, state, params)
    s = ctrl.settings
    lows = []
    for _ in range(round(sc.simulation.duration / sc.simulation.dt)):
        _, _, psi1, h0 = constraints(
            state.pos[:, :2], state.psi, state.speed, np.array([0]), np.array([1]),
            np.array([True]), s.separation, s.cbf_alpha1, s.cbf_alpha,
        )  # fmt: skip
        lows.append((psi1[0], h0[0]))
        state = step(state, params, controller=ctrl)
    lows = np.asarray(lows)
    assert lows[0, 0] > 0 and lows[0, 1] > 0
    assert ctrl.qp_solves > 0 and ctrl.infeasible == 0  # the filter acted, always feasibly
    # sampled at dt the condition holds to the integration error: psi1 (m^2/s) within 1e-3 of
    # its start, h0 = d^2 - r^2 >= 0 (the pair never closer than r)
    assert lows[:, 0].min() > -1e-3 * lows[0, 0]
    assert lows[:, 1].min() >= 0.0
    # the rules alone (no filter) fly into each other: the filter made the difference
    frames, _ = fly(pair("rules", (-300, 0), (0, -300), 0, 90, duration=30.0))
    assert np.linalg.norm(frames[:, 0] - frames[:, 1], axis=1).min() < s.separation


def test_every_peer_flies_a_swarm_encounter_with_an_intruder():
    from swarmguard.scenario import load_scenario, schedule

    for name in ("orca", "mvp", "cbf"):
        sc = load_scenario(
            "intruder", {"controller": name, "simulation.duration": 8.0,
                         "swarms[0].mechanism": "none"},
        )  # fmt: skip
        state, params = build(sc)
        ctrl = from_scenario(sc, state, params)
        n, r, m = schedule(sc)
        run = simulate(state, params, n, r, m, controller=ctrl)
        assert run.summary()["controller"]["cycles"] == n
        assert np.all(np.isfinite(run.final.pos))
