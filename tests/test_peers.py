"""The peer methods against their reference behaviour on hand geometry: ORCA's reciprocal
sidestep, MVP's prescribed displacement, the CBF's barrier (its derivative, its safe set) and
its QP against a reference solver."""

from __future__ import annotations

import numpy as np
import pytest

from swarmguard import build, simulate, step
from swarmguard.conflicts import cpa
from swarmguard.controllers import from_scenario, make_controller
from swarmguard.controllers.cbf import barrier, constraints, solve_reference, unordered_pairs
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


def test_cbf_barrier_derivative_is_the_formula():
    # h along a short flight with set turn rates, against ḣ = 2 m·v + g_i u_i + g_j u_j, in each
    # piece of t̄ (middle, at the horizon); mid-point rule, so the error is O(dt²)
    rng = np.random.default_rng(3)
    speed, dt, r, horizon = np.array([20.0, 17.0]), 1e-4, 20.0, 8.0
    pieces = set()
    for _ in range(40):
        pos = rng.uniform(-300, 300, size=(2, 2))
        psi, u = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-0.6, 0.6, 2)

        def h_at(t, pos=pos, psi=psi, u=u):
            # exact arcs of constant turn rate
            ps = psi + u * t
            x = pos + (speed / u)[:, None] * np.stack(
                [np.sin(ps) - np.sin(psi), -np.cos(ps) + np.cos(psi)], axis=1
            )
            return constraints(x, ps, speed, np.array([0]), np.array([1]), r, horizon, 1.0)

        g_i, g_j, _, _ = h_at(0.0)
        vel = speed[:, None] * np.stack([np.cos(psi), np.sin(psi)], axis=1)
        p, v = pos[1] - pos[0], vel[1] - vel[0]
        _, m, tbar = barrier(p[None], v[None], r, horizon)
        if tbar[0] == 0.0:
            continue  # opening: no condition
        pieces.add("horizon" if tbar[0] == horizon else "middle")
        want = 2.0 * float(m[0] @ v) + g_i[0] * u[0] + g_j[0] * u[1]
        got = (h_at(dt)[3][0] - h_at(-dt)[3][0]) / (2 * dt)
        assert got == pytest.approx(want, rel=1e-4, abs=1e-3)
    assert pieces == {"horizon", "middle"}


def test_cbf_straight_flight_keeps_a_pair_out_of_conflict():
    # the property that makes the QP feasible in the safe set: every pair with h >= 0 whose
    # closest approach is inside the look-ahead asks for no turn (b <= 0, u = 0 meets it)
    rng = np.random.default_rng(8)
    pos = rng.uniform(-400, 400, size=(300, 2))
    psi, speed = rng.uniform(-np.pi, np.pi, 300), rng.uniform(10, 30, 300)
    i, j = np.arange(0, 300, 2), np.arange(1, 300, 2)
    _, _, b, h = constraints(pos, psi, speed, i, j, 20.0, 8.0, 1.0)
    vel = speed[:, None] * np.stack([np.cos(psi), np.sin(psi)], axis=1)
    _, _, tbar = barrier(pos[j] - pos[i], vel[j] - vel[i], 20.0, 8.0)
    inner = (h >= 0) & (tbar < 8.0)
    assert inner.sum() > 30 and np.all(b[inner] <= 1e-9)
    # and a pair already in conflict asks for one (h < 0, closing: b > 0)
    assert np.all(b[(h < 0) & (tbar > 0)] > 0)


def test_cbf_qp_by_osqp_matches_the_reference():
    sc = pair("cbf", (-100, 0), (100, 0), 0, 180)
    state, params = build(sc)
    ctrl = from_scenario(sc, state, params)
    w = float(ctrl.settings.cbf_slack_weight)
    rng = np.random.default_rng(5)
    relaxed = hard = 0
    for _ in range(40):
        n, k = int(rng.integers(2, 6)), int(rng.integers(1, 7))
        rows_i = rng.integers(0, n, k)
        rows_j = (rows_i + rng.integers(1, n, k)) % n
        j_free = rng.random(k) < 0.7
        g_i, g_j = rng.normal(size=k), rng.normal(size=k)  # conditions in rad/s, as flown
        b = rng.normal(size=k) * 0.6
        u_nom, rmax = rng.normal(size=n) * 0.5, np.full(n, 0.7)
        u, delta = ctrl._solve(u_nom, rmax, g_i, g_j, b, rows_i, rows_j, j_free)
        want_u, want_d = solve_reference(u_nom, rmax, g_i, g_j, b, rows_i, rows_j, j_free, w)

        def cost(u, d, u_nom=u_nom):
            return float(np.sum((u - u_nom) ** 2) + w * np.sum(d))

        assert cost(u, delta) == pytest.approx(cost(want_u, want_d), rel=1e-3, abs=1e-4)
        # the hard conditions hold; the urgent ones hold up to their slack
        uj = np.where(j_free, u[rows_j], 0.0)
        lhs = g_i * u[rows_i] + g_j * uj
        assert np.all(lhs >= b - delta - 1e-3 * (1 + np.abs(b)))
        assert np.all(delta[b <= 0] == 0) and np.all(np.abs(u) <= 0.7 + 1e-9)
        relaxed += int(np.any(delta > 1e-3))
        hard += int(not np.any(delta > 1e-3))
    assert relaxed > 5 and hard > 5  # both kinds of QP were exercised


def test_cbf_flies_the_super_conflict_of_eight_clear_and_home():
    # the first version (a distance HOCBF, per-UAV halves of the pair conditions) had 5 collision
    # pairs and no UAV home here: its halves asked UAVs to turn away from the neighbours on both
    # sides at once (infeasible: u >= 0.0016 and u <= -0.0015 rad/s, traced), and the
    # least-violation fallback flew them on into the centre
    from swarmguard.conflicts import ConflictSettings
    from swarmguard.experiments.baselines import fly as fly_case
    from swarmguard.experiments.baselines import scenario_for, super_conflict

    sc = scenario_for(super_conflict(8, seed=0), "cbf")
    row = fly_case(sc, "super", "N=8", "cbf", ConflictSettings()).row()
    assert row["collision_pairs"] == 0 and row["nmac_events"] == 0
    assert row["min_sep_m"] > 0.95 * PeersConfig().separation
    assert row["completed"] == 1.0
    assert isinstance(row["cbf_qp_infeasible"], int)  # reported (docs/results.md has it)


def test_cbf_takes_each_pair_once_and_intruders_as_fixed():
    # members 0, 1, 2; 3 a scripted intruder: (0, 1) sensed both ways is one pair; (2, 3) and
    # (3, 2) are one pair with the member first (the intruder's rate is not a variable)
    member = np.array([True, True, True, False])
    i, j = unordered_pairs(np.array([0, 1, 2, 3, 1]), np.array([1, 0, 3, 2, 2]), member)
    assert sorted(zip(i.tolist(), j.tolist(), strict=True)) == [(0, 1), (1, 2), (2, 3)]


def test_cbf_barrier_never_negative_while_every_qp_is_feasible():
    # a 90-degree crossing set to meet at the origin: the barrier starts >= 0 and stays so
    sc = pair("cbf", (-300, 0), (0, -300), 0, 90, duration=30.0)
    state, params = build(sc)
    ctrl = from_scenario(sc, state, params)
    s = ctrl.settings
    hs = []
    for _ in range(round(sc.simulation.duration / sc.simulation.dt)):
        hs.append(
            constraints(
                state.pos[:, :2], state.psi, state.speed, np.array([0]), np.array([1]),
                s.separation, s.lookahead, s.cbf_alpha,
            )[3][0]
        )  # fmt: skip
        state = step(state, params, controller=ctrl)
    hs = np.asarray(hs)
    assert hs[0] > 0
    assert ctrl.qp_solves > 0 and ctrl.infeasible == 0  # the filter acted, always feasibly
    # sampled at dt the condition holds to the integration error: h (m²) never below
    # -1e-3 r², and the pair never closer than r
    assert hs.min() > -1e-3 * s.separation**2
    frames, _ = fly(pair("cbf", (-300, 0), (0, -300), 0, 90, duration=30.0))
    assert np.linalg.norm(frames[:, 0] - frames[:, 1], axis=1).min() > 0.99 * s.separation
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
