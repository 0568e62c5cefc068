"""Stability by eigenvalues (seed §4.3; docs/stability.md): closed forms against the Jacobian of the
simulator's own dynamics, and both against simulated flight."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from swarmguard import stability as st
from swarmguard.cli import main
from swarmguard.scenario import load_scenario, parse_scenario
from swarmguard.stability.dynamics import _size
from swarmguard.stability.numeric import _steps


def _match(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pair the two spectra one to one (least total distance); the distance of each pair."""
    assert a.size == b.size
    cost = np.abs(a[:, None] - b[None])
    i, j = linear_sum_assignment(cost)
    return cost[i, j], b[j]


PAIR_WEIGHTS = [
    {"cohesion": 1.0},
    {"cohesion": 1.0, "alliance": 0.5},
    {"cohesion": 0.5, "following": 0.5, "alliance": 2.0},
    {"cohesion": 1.0, "dispersion": 0.3, "alliance": 0.4},
    {"cohesion": 1.0, "dispersion": 0.7},  # real eigenvalues: (c + d) >= pi (c - d)
]


@pytest.mark.parametrize("planar", [True, False])
def test_pair_closed_form_agrees_with_simulator_jacobian(planar):
    worst = 0.0
    for speed, k_psi, w in itertools.product((10.0, 20.0, 40.0), (0.2, 0.5), PAIR_WEIGHTS):
        k_gamma = 0.7 * k_psi  # the two gains need not be equal
        args = (speed, k_psi, k_gamma, w.get("cohesion", 0), w.get("following", 0),
                w.get("alliance", 0))  # fmt: skip
        disp = w.get("dispersion", 0) > 0
        r0 = st.pair_analysis(*args).distance  # the ring without dispersion
        d_min = 2.0 * r0 if disp else 0.5 * r0
        c = st.case(
            2, speed, k_psi, k_gamma, w, min_interval=d_min, detection=20 * r0, planar=planar,
            min_turn_radius=1.0, uav={"max_roll_deg": 85.0, "load_factor_yaw": 20.0},
        )  # fmt: skip
        pa = c.pair()
        assert pa.valid, pa.conditions
        assert pa.dispersion_active == disp == pa.piecewise
        assert (0 < pa.urgency < 1) if disp else pa.urgency == 0  # g(r*), r0 < r* < d_min
        res = st.stability(c)
        assert res.verdict == "stable"
        assert res.piecewise == disp  # the look-ahead's corner, exactly where dispersion acts
        assert res.symmetry == ("translation x", "translation y", *(() if planar else ("translation z",)), "rotation")  # fmt: skip  # noqa: E501
        assert np.max(res.symmetry_residual) < 1e-6
        sides = [(pa.eigenvalues, res.eigenvalues)]
        if disp:  # the closing side too: its own spectrum, not the same as the opening one
            sides.append((pa.eigenvalues_closing, res.eigenvalues_closing))
            assert np.abs(pa.closing - pa.horizontal).max() > 1e-3
        for closed, numeric in sides:
            err, _ = _match(closed, numeric)
            worst = max(worst, float((err / np.abs(closed)).max()))
        # the equilibrium the solver found is the closed-form ring
        assert _size(c, res.equilibrium.x) == pytest.approx(pa.distance / 2, rel=1e-6)
        assert res.equilibrium.omega == pytest.approx(pa.omega, rel=1e-6)
    assert worst < 1e-4


def test_pair_with_dispersion_decays_at_the_piecewise_linear_rate():
    # the two linear pieces (opening, closing) flown exactly from the closed forms give the rate
    # the simulator flies; neither piece's own eigenvalues does
    w = {"cohesion": 1.0, "dispersion": 0.3, "alliance": 0.4}
    r0 = st.pair_analysis(10.0, 0.2, 0.14, 1.0, 0.0, 0.4).distance
    c = st.case(2, 10.0, 0.2, 0.14, w, min_interval=2 * r0, detection=20 * r0)
    pa, res = c.pair(), st.stability(c)
    assert res.piecewise and res.verdict == "stable"
    assert pa.decay_rate == pytest.approx(res.decay_rate, rel=0.02)
    assert -res.flown_rate == res.decay_rate
    opening, closing = -pa.horizontal.real.max(), -pa.closing.real.max()
    assert closing < pa.decay_rate < opening
    assert abs(pa.decay_rate - opening) > 0.05 * opening


def test_seed_claim_of_real_eigenvalues_needs_strong_dispersion():
    # cohesion alone: a damped oscillation, not the seed's negative real eigenvalues
    pa = st.pair_analysis(20.0, 0.3, cohesion=1.0, min_interval=10.0)
    assert np.abs(pa.horizontal.imag).max() > 0.1
    # active dispersion with (c + d) >= pi (c - d): all real and negative
    pa = st.pair_analysis(20.0, 0.3, cohesion=1.0, dispersion=0.6, min_interval=1e4)
    assert pa.dispersion_active and np.all(pa.horizontal.real < 0)
    assert np.abs(pa.horizontal.imag).max() == 0


def test_saturated_pair_is_marginal_and_oscillates_in_simulation():
    # k_psi pi / 2 > V / R_min: both members turn at the limit; the linearisation loses its damping
    c = st.case(2, speed=20.0, k_psi=1.0, weights={"cohesion": 1.0}, min_interval=30.0)
    assert not c.pair().conditions["turn rate unsaturated"][0]
    res = st.stability(c)
    assert res.verdict == "marginal"
    assert res.saturated == (0, 1)
    w = 2.0 * c.speed / 60.0  # 2 V / r* with r* = 2 R_min
    centre = np.sort(res.eigenvalues.imag[[k == "centre" for k in res.kinds]])
    assert centre == pytest.approx([-w, w], rel=1e-6)
    rate, _, dev = st.simulated_decay(c, res.equilibrium, amplitude=1e-4, duration=60.0)
    assert abs(rate) < 0.01  # neither decays nor grows: it keeps oscillating
    assert dev[-200:].max() > 0.3 * dev.max()


RING_N = [3, 4, 5, 8, 13, 20, 50]


@pytest.mark.parametrize("n", RING_N)
def test_ring_reduction_agrees_with_full_jacobian(n):
    k, v = 0.3, 20.0
    c = st.case(n, speed=v, k_psi=k, weights={"cohesion": 1.0})
    x0, om0 = st.guess(c)
    rng = np.random.default_rng(n)
    x0 = x0 + 1e-3 * rng.standard_normal(x0.size) * _steps(c, x0, 1.0)  # solver starts off it
    eq = st.find_equilibrium(c, x0, 1.02 * om0)
    assert eq.converged
    res = st.analyse(c, eq)
    ring = st.ring_analysis(n, v, k)
    assert _size(c, eq.x) == pytest.approx(ring.radius, rel=1e-8)
    # the whole spectrum, symmetry modes set apart, is the closed form of docs/stability.md §3
    err, _ = _match(ring.exact, res.eigenvalues)
    assert np.all(err <= 1e-4 * np.maximum(np.abs(ring.exact), 1e-2))
    # the reduction's eigenvalues (one member pursuing the centroid) are exact in n - 2 modes
    for mu in ring.reduced:
        assert np.sum(np.abs(res.eigenvalues - mu) < 1e-4 * abs(mu)) >= n - 2
    # every mode decays at k/2 except the n - 3 shape modes along the family of rings
    assert res.kinds.count("neutral") == max(n - 3, 0)
    moving = np.array([kd != "neutral" for kd in res.kinds])
    assert res.eigenvalues.real[moving] == pytest.approx(-k / 2, rel=1e-5)
    assert res.verdict == ("stable" if n == 3 else "marginal")


@pytest.mark.parametrize("n", [3, 10])
def test_ring_reduction_in_three_dimensions(n):
    c = st.case(n, speed=20.0, k_psi=0.3, k_gamma=0.5, weights={"cohesion": 1.0}, planar=False)
    res = st.stability(c)
    ring = st.ring_analysis(n, 20.0, 0.3, 0.5, planar=False)
    err, _ = _match(ring.exact, res.eigenvalues)
    assert np.all(err <= 1e-4 * np.maximum(np.abs(ring.exact), 1e-2))


def test_reduction_is_not_exact_with_truncated_sensing():
    # 20 members, each sensing only its 6 nearest: the centroid of the sensed is not the swarm's
    n = 20
    c = st.case(n, speed=20.0, k_psi=0.3, weights={"cohesion": 1.0}, max_neighbors=6)
    res = st.stability(c)
    assert res.equilibrium.converged
    ring = st.ring_analysis(n, 20.0, 0.3)
    err, _ = _match(ring.exact, res.eigenvalues)
    assert err.max() > 1e-2


def test_small_perturbation_decays_at_the_slowest_eigenvalue():
    c = st.case(2, speed=20.0, k_psi=0.3, weights={"cohesion": 1.0, "alliance": 0.5})
    res = st.stability(c)
    assert res.verdict == "stable"
    rate, _, dev = st.simulated_decay(c, res.equilibrium, amplitude=1e-4, duration=60.0)
    assert dev[-1] < 1e-2 * dev[0]
    assert -rate == pytest.approx(res.decay_rate, rel=0.10)


def _dispersed_ring(n: int, d: float) -> st.StabilityCase:
    """A ring whose neighbours are inside d_min (dispersion active between them), cohesion 1."""
    v, k = 20.0, 0.3
    rho = 2 * v * (1 + d) / (k * math.pi * (1 - d))  # radius at which the blend turns at V / rho
    s1, s2 = 2 * rho * math.sin(math.pi / n), 2 * rho * math.sin(2 * math.pi / n)
    w = {"cohesion": 1.0, "dispersion": d}
    return st.case(n, speed=v, k_psi=k, weights=w, min_interval=min(1.25 * s1, 0.5 * (s1 + s2)))


def test_weight_set_called_unstable_diverges_in_simulation():
    c = _dispersed_ring(6, 0.3)
    res = st.stability(c)
    # every neighbour pair disperses: a corner at each (the look-ahead), and both sides grow
    assert res.verdict == "unstable" and not res.kinks and len(res.switches) == 6
    assert res.eigenvalues.real.max() > 0.05 and res.eigenvalues_closing.real.max() > 0.05
    rate, _, dev = st.simulated_decay(
        c, res.equilibrium, amplitude=1e-10, duration=200.0, start=0.5
    )
    assert dev[-1] > 1e4 * dev[0]  # it leaves the equilibrium
    assert rate == pytest.approx(-res.decay_rate, rel=0.10)  # the analysis' shorter flight
    lo, hi = sorted([res.eigenvalues.real.max(), res.eigenvalues_closing.real.max()])
    assert 0.9 * lo < rate < 1.1 * hi  # between the two pieces' growth


def test_defaults_have_a_stable_piecewise_linear_ring():
    # the defaults' dispersion (10) now pushes by its urgency (d_min - r)/(r - R_c): the pair has
    # a ring just inside d_min (D = d g(r*) = 0.29 < c = 0.75), no longer the switch at d_min.
    # The look-ahead leaves a corner there (closing / opening); both pieces decay, and so does
    # the flown perturbation, at the rate of the two pieces together
    sc = load_scenario("single-swarm")
    c = st.case_from_scenario(sc, count=2)
    assert any("homing" in n for n in c.notes)
    pa, res = c.pair(), st.stability(c)
    assert pa.valid and pa.piecewise
    assert res.verdict == "stable" and res.piecewise and not res.kinks and not res.saturated
    assert pa.distance == pytest.approx(58.4327, abs=1e-4)  # inside d_min = 60 m
    assert 2 * _size(c, res.equilibrium.x) == pytest.approx(pa.distance, rel=1e-6)
    assert abs(res.equilibrium.omega) == pytest.approx(abs(pa.omega), rel=1e-6)
    for closed, numeric in ((pa.eigenvalues, res.eigenvalues),
                            (pa.eigenvalues_closing, res.eigenvalues_closing)):  # fmt: skip
        assert np.all(numeric.real < 0)  # every non-symmetry mode decays, on both sides
        err, _ = _match(closed, numeric)
        assert np.all(err < 1e-4 * np.abs(closed))
    # flown: the discrete step shifts the rate by O(|mu|^2 dt) (|mu| = 2 1/s); at dt = 0.01 s
    raw = sc.model_dump(exclude={"defaults"})
    raw["simulation"].update(dt=0.01, record_interval=0.01)
    fine = st.case_from_scenario(parse_scenario(raw, sc.name), count=2)
    assert st.stability(fine).decay_rate == pytest.approx(pa.decay_rate, rel=0.10)


def test_cli_writes_table_verdict_and_figure(tmp_path, capsys):
    sc = tmp_path / "pair.toml"
    sc.write_text(
        'name = "pair"\n[[swarms]]\ncount = 2\nspread = 100.0\nuav = { k_psi = 0.3 }\n'
        "weights = { cohesion = 1.0, following = 0.0, homing = 0.0, dispersion = 0.0,"
        " alliance = 0.5 }\n"
    )
    out = tmp_path / "out"
    assert main(["stability", str(sc), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "verdict: stable" in text and "slowest decay rate: 0.1 1/s" in text
    data = json.loads((out / "stability.json").read_text())
    assert data["verdict"] == "stable" and data["closed_form"]["valid"]
    assert (out / "stability_eigenvalues.png").stat().st_size > 1000
    sweep = tmp_path / "sweep"
    assert main(["stability", str(sc), "--sweep", "cohesion=0.5:2:4", "--out", str(sweep)]) == 0
    rows = json.loads((sweep / "sweep.json").read_text())["rows"]
    # closed form: the slowest rate is k_psi c / (2 (c + a))
    assert [r["max_real"] for r in rows] == pytest.approx(
        [-0.3 * c / (2 * (c + 0.5)) for c in (0.5, 1.0, 1.5, 2.0)], rel=1e-6
    )
    assert (sweep / "stability_sweep.png").exists()


@pytest.mark.parametrize(
    "argv, key",
    [
        (["--sweep", "cohesion=0:3"], "--sweep"),
        (["--sweep", "homing=0:3:5"], "--sweep"),
        (["--sweep", "cohesion=-1:3:5"], "--sweep"),
        (["--count", "1"], "count"),
        (["--swarm", "3"], "--swarm"),
    ],
)
def test_cli_user_mistakes_exit_2_and_write_nothing(tmp_path, capsys, argv, key):
    out = tmp_path / "out"
    assert main(["stability", "single-swarm", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0]
    assert not out.exists()
