"""The budget: jobs too large for the memory, or with overflowing sizes, are refused with one line
and exit 2 before anything is allocated."""

from __future__ import annotations

import numpy as np
import pytest

from swarmguard import budget
from swarmguard.budget import BudgetError
from swarmguard.cli import main
from swarmguard.scenario import ScenarioError, load_scenario


def _one_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("swarmguard: error: "), err
    return lines[0]


@pytest.mark.parametrize(
    ("text", "value"),
    [("123", 123), ("8G", 8 * 1024**3), ("1.5k", 1536), ("2 MiB", 2 * 1024**2), ("1e3", 1000)],
)
def test_parse_size(text, value):
    assert budget.parse_size(text) == value


@pytest.mark.parametrize("text", ["", "lots", "-1G", "0", "8X"])
def test_parse_size_rejects(text):
    with pytest.raises(BudgetError, match="SWARMGUARD_MAX_MEMORY"):
        budget.parse_size(text)


def test_limit_from_environment_or_meminfo(monkeypatch):
    monkeypatch.setenv("SWARMGUARD_MAX_MEMORY", "1G")
    assert budget.memory_limit() == 1024**3
    monkeypatch.delenv("SWARMGUARD_MAX_MEMORY")
    limit = budget.memory_limit()
    assert 0 < limit < float("inf")
    assert issubclass(BudgetError, ScenarioError)


def test_estimates_grow_with_the_sizes():
    small = budget.run_cost(load_scenario("single-swarm", {"simulation.duration": 10.0}))
    large = budget.run_cost(load_scenario("single-swarm", {"simulation.duration": 1000.0}))
    assert 0 < small.bytes < large.bytes and 0 < small.seconds < large.seconds
    assert large.key == "simulation.duration"
    assert budget.domain_cost(101).bytes == pytest.approx(101**3 * budget.NODE_BYTES, rel=0.01)


def test_overflowing_duration_is_refused_by_load_scenario():
    with pytest.raises(BudgetError, match=r"simulation\.duration") as info:
        load_scenario("single-swarm", {"simulation.duration": 1e308, "simulation.dt": 1e-3})
    assert "inf" in str(info.value)


def test_too_many_uavs_is_refused_naming_the_need_and_the_limit(monkeypatch):
    monkeypatch.setenv("SWARMGUARD_MAX_MEMORY", "100M")
    with pytest.raises(BudgetError) as info:
        load_scenario("single-swarm", {"swarms": [{"count": 10**6, "spread": 1e6}]})
    msg = str(info.value)
    assert "swarms[*].count" in msg and "1000000" in msg and "100.0 MiB" in msg and "GiB" in msg


def test_cli_refuses_a_long_recorded_run(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("SWARMGUARD_MAX_MEMORY", "50M")
    out = tmp_path / "r"
    assert main(["run", "single-swarm", "--duration", "1e7", "--out", str(out)]) == 2
    line = _one_line(capsys)
    assert "simulation.duration" in line and "50.0 MiB" in line
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("argv", "key"),
    [
        (["domain", "--grid", "100000"], "--grid"),
        (["domain", "--horizon", "1e308"], "--horizon"),
        (["stability", "--count", "1000000"], "--count"),
        (["stability", "--sweep", "cohesion=0:1:1000000000000"], "--sweep"),
        (["experiment", "campaign", "--n", "1000000000000"], "--n"),
        (["experiment", "campaign", "--duration", "1e308"], "--duration"),
        (["experiment", "runtime", "--rule-sizes", "1e12"], "--rule-sizes"),
    ],
)
def test_cli_commands_check_the_budget_first(tmp_path, capsys, argv, key):
    out = tmp_path / "out"
    assert main([*argv, "--out", str(out)]) == 2
    assert key in _one_line(capsys)
    assert list(tmp_path.iterdir()) == []


def test_memory_errors_end_in_one_line(tmp_path, monkeypatch, capsys):
    import swarmguard.scenario as scenario

    def greedy(sc):
        return np.empty((10**8, 10**8))  # numpy's ArrayMemoryError, a MemoryError

    monkeypatch.setattr(scenario, "build", greedy)
    out = tmp_path / "r"
    assert main(["run", "single-swarm", "--duration", "1", "--out", str(out)]) == 2
    assert "out of memory" in _one_line(capsys)
    assert list(tmp_path.iterdir()) == []
