"""The Python API's boundary: step and simulate refuse malformed states and params with a clear
ValueError instead of handing them to a compiled kernel (issue 10)."""

from __future__ import annotations

import numpy as np
import pytest

import swarmguard as sg
from swarmguard.simulate import check_inputs, check_inputs_reference, simulate, step


@pytest.fixture(scope="module", params=["intruder", "single-swarm"])
def built(request):
    """Two swarms (the general step) and one small swarm (the one-call step, whose check is
    inside the call: stepped once first, so its params take that path from then on)."""
    state, params = sg.build(sg.load_scenario(request.param, {"simulation.duration": 1.0}))
    if params.n_swarms == 1:
        import importlib

        sim = importlib.import_module("swarmguard.simulate")
        step(state, params)
        assert params in sim._SMALL_PLANS and state.n <= 96  # the one-call path from now on
    return state, params


def _arr(state, name, i, value):
    a = getattr(state, name).copy()
    a[i] = value
    return state.evolve(**{name: a})


BAD_STATES = {
    "swarm beyond n_swarms": (lambda s, p: _arr(s, "swarm", 0, p.n_swarms), "state.swarm"),
    "negative swarm": (lambda s, p: _arr(s, "swarm", 3, -1), "state.swarm"),
    "pos NaN": (lambda s, p: _arr(s, "pos", (2, 1), np.nan), "state.pos"),
    "pos inf": (lambda s, p: _arr(s, "pos", (0, 2), np.inf), "state.pos"),
    "pos shape": (lambda s, p: s.evolve(pos=s.pos[:, :2].copy()), "state.pos"),
    "psi NaN": (lambda s, p: _arr(s, "psi", 1, np.nan), "state.psi"),
    "gamma inf": (lambda s, p: _arr(s, "gamma", 1, -np.inf), "state.gamma"),
    "speed NaN": (lambda s, p: _arr(s, "speed", 4, np.nan), "state.speed"),
    "speed zero": (lambda s, p: _arr(s, "speed", 4, 0.0), "state.speed"),
    "speed negative": (lambda s, p: _arr(s, "speed", 4, -20.0), "state.speed"),
    "psi length": (lambda s, p: s.evolve(psi=s.psi[:-1].copy()), "state.psi"),
    "swarm float": (lambda s, p: s.evolve(swarm=s.swarm.astype(float)), "state.swarm"),
    "pos a list": (lambda s, p: s.evolve(pos=s.pos.tolist()), "state.pos"),
    "waypoint past the list": (
        lambda s, p: _arr(s, "waypoint", 0, p.waypoints.shape[0] + 1),
        "state.waypoint",
    ),
    "waypoint below -1": (lambda s, p: _arr(s, "waypoint", 0, -2), "state.waypoint"),
    "partner beyond N": (lambda s, p: _arr(s, "partner", 0, s.n), "state.partner"),
    "partner below -1": (lambda s, p: _arr(s, "partner", 0, -5), "state.partner"),
}


@pytest.mark.parametrize("backend", ["compiled", "reference"])
@pytest.mark.parametrize("case", list(BAD_STATES))
def test_step_rejects_a_bad_state(built, case, backend):
    state, params = built
    make, field = BAD_STATES[case]
    bad = make(state, params)
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        step(bad, params, backend=backend)
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        simulate(bad, params, 3)
    # the compiled check and its NumPy version agree on the message
    with pytest.raises(ValueError) as fast:
        check_inputs(bad, params)
    with pytest.raises(ValueError) as slow:
        check_inputs_reference(bad, params)
    assert str(fast.value) == str(slow.value)


@pytest.mark.parametrize("name", ["k_psi", "collision_radius", "weights", "scripted", "lookahead"])
def test_step_rejects_params_of_the_wrong_length(built, name):
    state, params = built
    short = params.evolve(**{name: getattr(params, name)[:-1].copy()})
    with pytest.raises(ValueError, match=rf"params\.{name}: expected {state.n} rows"):
        step(state, short)
    with pytest.raises(ValueError, match=rf"params\.{name}"):
        simulate(state, short, 2)


def test_a_good_state_passes_and_the_route_done_index_is_allowed(built):
    state, params = built
    check_inputs(state, params)
    check_inputs_reference(state, params)
    # past the route's last waypoint (route done) is a valid index; one more is not
    done = state.evolve(waypoint=np.where(params.waypoint_last >= 0, params.waypoint_last + 1, -1))
    step(done, params)
    with pytest.raises(ValueError, match=r"state\.waypoint"):
        step(done.evolve(waypoint=done.waypoint + (params.waypoint_last >= 0)), params)


@pytest.mark.parametrize("scenario", ["two-swarms", "single-swarm"])
def test_a_state_changed_in_place_after_step_is_still_checked(scenario):
    # step's output is a record of plain arrays: a caller may write into them before the next
    # step; an out-of-range id must still be refused, not reach a compiled kernel (segfault).
    # One small swarm: the second step is the one-call path, its check inside the call
    state, params = sg.build(sg.load_scenario(scenario, {"simulation.duration": 1.0}))
    s1 = step(state, params)
    s1.swarm[0] = 10**6
    with pytest.raises(ValueError, match=r"state\.swarm"):
        step(s1, params)
    state, params = sg.build(sg.load_scenario(scenario, {"simulation.duration": 1.0}))
    s2 = step(state, params)
    s2.pos[0, 0] = np.nan
    with pytest.raises(ValueError, match=r"state\.pos"):
        step(s2, params)


def test_simulate_checks_once(built, monkeypatch):
    import importlib

    sim = importlib.import_module("swarmguard.simulate")  # the module, not the function
    state, params = built
    calls = []
    real = sim.check_inputs
    monkeypatch.setattr(sim, "check_inputs", lambda s, p: (calls.append(1), real(s, p)))
    simulate(state, params, 20)
    assert len(calls) == 1


def test_swarm_id_beyond_n_swarms_never_reaches_a_kernel(built):
    # before issue 10 this wrote out of bounds inside the compiled route kernel
    state, params = built
    bad = _arr(state, "swarm", 0, 10**6)
    with pytest.raises(
        ValueError, match=rf"state\.swarm: expected ids in \[0, {params.n_swarms}\)"
    ):
        step(bad, params)


def test_simulate_refuses_a_run_too_long_to_hold(built):
    from swarmguard.budget import BudgetError

    state, params = built
    with pytest.raises(BudgetError, match="of memory"):
        simulate(state, params, 10**12)
