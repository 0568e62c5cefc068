"""The learning environments: PettingZoo and Gymnasium API checks, seeding, the rule baseline
against the simulator, the shield against random actions, agent death, the compiled kernels
against their NumPy oracles."""

from __future__ import annotations

import importlib

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

import swarmguard as sg
from swarmguard.envs import ENV_ID, RewardWeights, SwarmGymEnv, SwarmParallelEnv
from swarmguard.envs.observe import contacts, contacts_reference, observe, observe_reference
from swarmguard.envs.reward import progress_along_route, progress_along_route_reference
from swarmguard.envs.world import sense

#: two swarms of 8 head-on, 600 m apart: random actions collide within 1,000 steps (50 s)
CLOSE = {"swarms[0].center": [-300.0, 0.0, 100.0], "swarms[1].center": [300.0, 0.0, 100.0]}


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    # the cache the safety tests share: the default pair tables (41^3, the same spec as
    # test_safety's pair scenarios) are solved once per session, by whichever test comes first
    monkeypatch.setenv("SWARMGUARD_CACHE", str(tmp_path_factory.getbasetemp() / "safety-cache"))


def test_parallel_api():
    parallel_api_test(SwarmParallelEnv("crossing", max_steps=40), num_cycles=50)


def test_gymnasium_env_checker():
    env = gym.make(ENV_ID, scenario="intruder", max_steps=40)
    check_env(env.unwrapped)
    assert isinstance(env.unwrapped, SwarmGymEnv)


def _episode(env, seed, steps, rng_seed=0):
    rng = np.random.default_rng(rng_seed)
    obs, _ = env.reset(seed=seed)
    out = [np.stack([obs[a] for a in env.agents])]
    rewards = []
    for _ in range(steps):
        acts = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
        obs, rew, _, _, _ = env.step(acts)
        out.append(np.stack(list(obs.values())))
        rewards.append(list(rew.values()))
    return out, rewards


def test_parallel_seeding_is_deterministic():
    env = SwarmParallelEnv("crossing", max_steps=100)
    a, ra = _episode(env, 7, 30)
    b, rb = _episode(SwarmParallelEnv("crossing", max_steps=100), 7, 30)
    c, _ = _episode(env, 8, 30)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True)) and ra == rb
    assert not np.array_equal(a[0], c[0])  # another seed, another world


def test_gym_seeding_is_deterministic_and_vector_form_runs():
    def run(seed):
        env = SwarmGymEnv("intruder", max_steps=100)
        env.action_space.seed(0)
        obs, _ = env.reset(seed=seed)
        seen = [obs]
        for _ in range(30):
            obs, *_ = env.step(env.action_space.sample())
            seen.append(obs)
        return np.stack(seen)

    assert np.array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))
    vec = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="sync", scenario="intruder")
    obs, _ = vec.reset(seed=[1, 2])
    assert obs.shape == (2, vec.single_observation_space.shape[0])
    assert not np.array_equal(obs[0], obs[1])
    obs, rew, *_ = vec.step(vec.action_space.sample())
    assert rew.shape == (2,) and np.isfinite(rew).all()
    vec.close()


def test_rule_baseline_flies_as_the_simulator():
    """Every UAV an agent, each flying the rules' own action: the same flight as simulate()."""
    env = SwarmParallelEnv("crossing", max_steps=1000)
    env.reset()  # the scenario's own seed
    for _ in range(200):
        env.world.step(env.world.rule_actions())
    sc = sg.load_scenario("crossing")
    run = sg.simulate(*sg.build(sc), 200)
    assert np.abs(env.world.state.pos - run.final.pos).max() < 1e-6
    # and the flight differs from flying straight, so the check could fail
    straight = SwarmParallelEnv("crossing", max_steps=1000)
    straight.reset()
    for _ in range(200):
        straight.world.step(np.zeros((16, 2)))
    assert np.abs(straight.world.state.pos - run.final.pos).max() > 1.0


def test_angles_action_reaches_the_desired_heading():
    env = SwarmParallelEnv("crossing", action="angles", max_steps=1000)
    env.reset()
    want = np.full((16, 2), [0.5, 0.0])  # heading pi/2 (north)
    for _ in range(400):
        env.world.step(want)
    psi = env.world.state.psi[env.world.rows]
    assert np.allclose(psi, np.pi / 2, atol=1e-3)


@pytest.mark.parametrize("seed", [5, 6, 7])
def test_shield_prevents_every_collision_of_random_actions(seed):
    """1,000 random-action steps, the same actions with and without the shield (default tables:
    41^3, preset medium; docs/results.md has the coarse 15^3 tables letting collisions through)."""
    result = {}
    for shield in (False, True):
        env = SwarmParallelEnv("head-on", overrides=CLOSE, shield=shield, max_steps=1000)
        env.reset(seed=seed)
        rng = np.random.default_rng(0)
        hits, overridden, steps = set(), 0, 0
        while env.agents:
            draw = {a: rng.uniform(-1, 1, 2) for a in env.possible_agents}  # same per step
            _, _, term, _, info = env.step({a: draw[a] for a in env.agents})
            steps += 1
            hits |= {a for a in term if term[a] and info[a]["collided"]}
            overridden += sum(info[a]["shield"] for a in info)
        result[shield] = (hits, overridden, steps)
    off, on = result[False], result[True]
    assert len(off[0]) >= 2 and off[1] == 0  # random actions collide; nothing shields them
    assert on[0] == set() and on[1] > 0 and on[2] == 1000  # the shield acted, nobody collided


def test_agent_death_follows_pettingzoo():
    env = SwarmParallelEnv("head-on", overrides=CLOSE, max_steps=1000)
    env.reset(seed=5)
    rng = np.random.default_rng(0)
    while env.agents:
        draw = {a: rng.uniform(-1, 1, 2) for a in env.possible_agents}
        before = list(env.agents)
        obs, rew, term, _, info = env.step({a: draw[a] for a in before})
        assert list(obs) == before  # the dead get their last observation this step...
        dead = [a for a in before if term[a]]
        if dead:
            assert info[dead[0]]["collided"] or info[dead[0]]["left_area"]
            assert rew[dead[0]] < -5.0  # the collision or area penalty
            assert not set(dead) & set(env.agents)  # ...and are gone from then on
            assert env.world.state.n == 16 - len(dead)  # the world flies without them
            break
    else:
        pytest.fail("no agent terminated")


def test_dict_api_hands_out_independent_objects():
    """The dicts are built from the world's arrays in bulk: each agent still gets its own info
    dict, and an observation kept from one step is not overwritten by the next."""
    env = SwarmParallelEnv("crossing", shield=True, max_steps=100)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    kept, copies = [], []
    for _ in range(20):
        obs, rew, term, trunc, info = env.step(
            {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
        )
        assert list(obs) == list(rew) == list(term) == list(trunc) == list(info)
        assert all(type(v) is bool for v in (*term.values(), *trunc.values()))
        assert all(type(v) is float for v in rew.values())
        assert all(
            type(i["shield"]) is bool and type(i["safety_class"]) is int for i in info.values()
        )
        assert len({id(i) for i in info.values()}) == len(info)  # one dict per agent
        first, second = list(info)[:2]
        info[first]["mine"] = 1  # a wrapper may write into an agent's info...
        assert "mine" not in info[second]  # ...without touching another's
        kept.append(obs)
        copies.append({a: o.copy() for a, o in obs.items()})
    assert all(
        np.array_equal(k[a], c[a]) for k, c in zip(kept, copies, strict=True) for a in k
    )  # earlier observations keep their values
    assert not np.array_equal(kept[0][first], kept[-1][first])  # and the world did move
    _, _, _, _, info = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    assert all("mine" not in i for i in info.values())  # no template leaked a key


def test_nan_and_infinite_actions_are_straight_and_clipped():
    runs = []
    for acts in ([[np.nan, np.inf], [-np.inf, np.nan]], [[0.0, 1.0], [-1.0, 0.0]]):
        env = SwarmParallelEnv("crossing", max_steps=100)
        env.reset()
        a = np.resize(np.array(acts), (env.world.rows.size, 2))
        for _ in range(10):
            env.world.step(a)
        runs.append(env.world.state.pos.copy())
    assert np.array_equal(runs[0], runs[1])


def test_rewards_weights_and_bad_options():
    with pytest.raises(ValueError, match="reward weight spacing"):
        RewardWeights(spacing=-1.0)
    with pytest.raises(ValueError, match="learners"):
        SwarmParallelEnv("crossing", learners=["nope"])
    with pytest.raises(ValueError, match="action"):
        SwarmParallelEnv("crossing", action="thrust")
    with pytest.raises(ValueError, match="intruder"):
        SwarmGymEnv("intruder", learner=8)  # UAV 8 is the intruder
    env = SwarmParallelEnv("crossing", learners=["swarm 2"], reward=RewardWeights(spacing=0.0))
    env.reset()
    assert env.possible_agents == [f"uav_{i}" for i in range(8, 16)]
    _, rew, *_ = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    # flying straight east-north: progress near 1 along the route north, no spacing term
    assert all(0.9 < r <= 1.0 for r in rew.values())


def test_kernels_match_their_oracles():
    env = SwarmParallelEnv("crossing", max_steps=1000)
    env.reset()
    rng = np.random.default_rng(1)
    for _ in range(100):
        env.world.step(rng.uniform(-1, 1, (env.world.rows.size, 2)))
    w = env.world
    s, p = w.state, w.params
    mates, threats = sense(s, p)
    target = np.where(np.arange(s.n)[:, None] % 3 == 0, np.nan, s.pos + 100.0)  # some without
    args = (w.layout, s.pos, s.psi, s.gamma, p.detection, target, w.rows)
    nb = (mates.idx[w.rows], threats.idx[w.rows])
    assert np.allclose(observe(*args, *nb), observe_reference(*args, *nb), atol=1e-6)
    got = contacts(s.pos, p.collision_radius * 20, mates.idx, threats.idx)
    want = contacts_reference(s.pos, p.collision_radius * 20, mates.idx, threats.idx)
    assert np.array_equal(got[0], want[0]) and np.allclose(got[1], want[1])
    moved = s.pos + np.random.default_rng(2).normal(0, 1, s.pos.shape)
    a = progress_along_route(s.pos, moved, s.waypoint, p, w.rows)
    assert np.allclose(a, progress_along_route_reference(s.pos, moved, s.waypoint, p, w.rows))
    parts = w.layout.split(observe(*args, *nb))
    assert parts["mates"].shape == (w.rows.size, w.layout.k_mates, 6)
    assert set(np.unique(parts["mate_mask"])) <= {0.0, 1.0}


@pytest.mark.parametrize("learners", [None, ["swarm 2"]])
def test_step_outcome_matches_its_oracle(learners):
    """The step's one-pass kernel (contacts, area, reward terms, observations) against the NumPy
    twins it replaces, with some UAVs colliding and some learners outside the area; every UAV
    learning (observations of all rows, in order) and half of them (rows mapped through
    ``row_of``)."""
    from swarmguard.envs.outcome import outcome, outcome_reference

    env = SwarmParallelEnv("crossing", learners=learners, max_steps=1000)
    env.reset()
    rng = np.random.default_rng(1)
    for _ in range(60):
        env.world.step(rng.uniform(-1, 1, (env.world.rows.size, 2)))
    w = env.world
    s0, p = w.state, w.params
    mates, threats = sense(s0, p)
    s1 = sg.step(s0, p)
    # a radius at the 30th percentile of the nearest sensed distances: some pairs in contact
    _, near = contacts_reference(s1.pos, p.collision_radius, mates.idx, threats.idx)
    p = p.evolve(collision_radius=np.full(s1.n, np.quantile(near[np.isfinite(near)], 0.3)))
    target = np.where(np.arange(s1.n)[:, None] % 3 == 0, np.nan, s1.pos + 100.0)
    area = (np.quantile(s1.pos, 0.1, axis=0), s1.pos.max(axis=0) + 1.0)  # some learners outside
    shield = rng.random(w.rows.size) < 0.3
    got = outcome(
        w.layout, w._weights, s0.pos, s1, p, target, w.rows, w._row_of, mates.idx, threats.idx,
        area, shield,
    )  # fmt: skip
    want = outcome_reference(
        w.layout, w.reward_weights, s0.pos, s1, p, target, w.rows, mates.idx, threats.idx, area,
        shield,
    )  # fmt: skip
    assert got.collided.any() and got.left_area.any() and not got.dead.all()
    for name in ("collided", "left_area", "dead", "obs"):
        assert np.array_equal(getattr(got, name), getattr(want, name)), name
    for name in ("progress", "spacing", "reward"):
        assert np.allclose(getattr(got, name), getattr(want, name), rtol=0, atol=1e-12), name
    low, high = w.layout.limits
    assert ((got.obs >= low) & (got.obs <= high)).all()


def test_the_step_reuses_the_observations_route_exactly():
    """``SwarmWorld.step`` hands the route it computed for the observations to the next
    simulator step (``step(..., routed=...)``): the episode is bit for bit the one that
    computes it again, through deaths (after which it is computed again) and a state replaced
    from outside (the route of the old one is not used). One swarm learns, so the route steers
    the other's rules."""
    envs = [
        SwarmParallelEnv(
            "head-on", learners=["swarm 1"], overrides=CLOSE, area_margin=20.0, max_steps=400
        )
        for _ in range(2)
    ]
    for env in envs:
        env.reset(seed=5)
    rng = np.random.default_rng(0)
    deaths = reused = steps = 0
    while envs[0].agents:
        draw = {a: rng.uniform(-1, 1, 2) for a in envs[0].agents}
        w = envs[0].world
        reused += w._routed is not None and w._routed[0] is w.state
        envs[1].world._routed = None  # computed by the step itself
        if steps == 10:  # both sent on to their next waypoint from outside: a new state
            for env in envs:
                s, p = env.world.state, env.world.params
                env.world.state = s.evolve(waypoint=np.minimum(s.waypoint + 1, p.waypoint_last + 1))
        out = [env.step(draw) for env in envs]
        assert list(out[0][0]) == list(out[1][0])
        assert all(np.array_equal(out[0][0][a], out[1][0][a]) for a in out[0][0])
        assert out[0][1] == out[1][1] and out[0][2] == out[1][2]
        assert np.array_equal(envs[0].world.state.pos, envs[1].world.state.pos)
        deaths += sum(out[0][2].values())
        steps += 1
    assert deaths > 0 and 0 < reused < steps


def test_the_rules_are_skipped_only_where_nothing_reads_them(monkeypatch):
    """When every UAV learns, the step does not compute the rules' command (the learners'
    rates replace all of it): the episode is bit for bit the one that computes it, through
    deaths. With one swarm learning, or a controller that claims every UAV but leaves one to
    the rules (a NaN rate), the rules run."""
    simulate = importlib.import_module("swarmguard.simulate")  # the module, not the function
    calls = []
    real = simulate.rules_and_blend
    monkeypatch.setattr(simulate, "rules_and_blend", lambda *a: calls.append(1) or real(*a))
    runs = []
    for skip in (True, False):
        monkeypatch.setattr(simulate, "SKIP_OVERRIDDEN_RULES", skip)
        env = SwarmParallelEnv("head-on", overrides=CLOSE, area_margin=20.0, max_steps=150)
        env.reset(seed=5)
        rng = np.random.default_rng(0)
        calls.clear()
        obs, deaths = [], 0
        while env.agents:
            out = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
            obs.append(out[0])
            deaths += sum(out[2].values())
        runs.append((env.world.state, obs, len(calls), deaths))
    (s_skip, o_skip, c_skip, d_skip), (s_full, o_full, c_full, _) = runs
    assert c_skip == 0 and c_full == 150 and d_skip > 0
    assert np.array_equal(s_skip.pos, s_full.pos) and np.array_equal(s_skip.psi, s_full.psi)
    assert all(
        a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
        for a, b in zip(o_skip, o_full, strict=True)
    )
    monkeypatch.setattr(simulate, "SKIP_OVERRIDDEN_RULES", True)
    env = SwarmParallelEnv("head-on", learners=["swarm 1"], max_steps=5)
    env.reset(seed=5)
    calls.clear()
    env.step({a: np.zeros(2) for a in env.agents})
    assert len(calls) == 1  # one swarm learns: the other flies the rules

    class Liar:  # claims every UAV, then leaves UAV 0 to the rules
        def replaces_rules(self, state, params):
            return True

        def command(self, state, params, target, mates, threats):
            rp, rg = np.zeros(state.n), np.zeros(state.n)
            rp[0] = rg[0] = np.nan
            return rp, rg

    state, params = sg.build(sg.load_scenario("head-on"))
    calls.clear()
    got = sg.step(state, params, controller=Liar())
    assert len(calls) == 1
    monkeypatch.setattr(simulate, "SKIP_OVERRIDDEN_RULES", False)
    want = sg.step(state, params, controller=Liar())
    assert np.array_equal(got.pos, want.pos) and np.array_equal(got.psi, want.psi)
