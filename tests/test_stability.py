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
from swarmguard.scenario import load_scenario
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
                w.get("alliance", 0), w.get("dispersion", 0))  # fmt: skip
        disp = w.get("dispersion", 0) > 0
        r = st.pair_analysis(*args, min_interval=1e9).distance  # the ring it predicts
        d_min = 2.0 * r if disp else 0.5 * r
        c = st.case(
            2, speed, k_psi, k_gamma, w, min_interval=d_min, detection=10 * r, planar=planar,
            min_turn_radius=1.0, uav={"max_roll_deg": 85.0, "load_factor_yaw": 20.0},
        )  # fmt: skip
        pa = c.pair()
        assert pa.valid, pa.conditions
        assert pa.dispersion_active == disp
        res = st.stability(c)
        assert res.verdict == "stable"
        assert res.symmetry == ("translation x", "translation y", *(() if planar else ("translation z",)), "rotation")  # fmt: skip  # noqa: E501
        assert np.max(res.symmetry_residual) < 1e-6
        err, _ = _match(pa.eigenvalues, res.eigenvalues)
        rel = err / np.abs(pa.eigenvalues)
        worst = max(worst, float(rel.max()))
        # the equilibrium the solver found is the closed-form ring
        assert _size(c, res.equilibrium.x) == pytest.approx(r / 2, rel=1e-6)
        assert res.equilibrium.omega == pytest.approx(pa.omega, rel=1e-6)
    assert worst < 1e-4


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
    assert res.verdict == "unstable" and not res.kinks
    rate, _, dev = st.simulated_decay(
        c, res.equilibrium, amplitude=1e-10, duration=200.0, start=0.5
    )
    assert dev[-1] > 1e4 * dev[0]  # it leaves the equilibrium
    assert rate == pytest.approx(-res.decay_rate, rel=0.10)  # at the rate the analysis gives


def test_defaults_have_no_smooth_equilibrium():
    # the defaults' dispersion (10) outweighs cohesion + following (0.75): the pair sits on the
    # dispersion switch and weaves (docs/model.md "known behaviour"); the verdict says so
    c = st.case_from_scenario(load_scenario("single-swarm"), count=2)
    assert any("homing" in n for n in c.notes)
    res = st.stability(c)
    assert res.verdict == "non-smooth"
    assert "d_min = 60" in res.notes[-1]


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
