"""The budget: jobs too large for the memory, or with overflowing sizes, are refused with one line
and exit 2 before anything is allocated."""

from __future__ import annotations

import warnings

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


def _status(argv) -> int:
    """main's exit status, whether it returns it or argparse exits."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["experiment", "runtime", "--sizes", "inf"], "--sizes"),
        (["experiment", "runtime", "--sizes", "nan"], "--sizes"),
        (["experiment", "runtime", "--sizes", "2.5"], "--sizes"),
        (["experiment", "runtime", "--sizes", ""], "--sizes"),
        (["experiment", "runtime", "--rule-sizes", "1e400"], "--rule-sizes"),
        (["experiment", "campaign", "--altitude-gap", "inf", "--n", "1"], "--altitude-gap"),
        (["experiment", "campaign", "--altitude-gap", "nan", "--n", "1"], "--altitude-gap"),
        (["experiment", "campaign", "--altitude-gap", "1e308", "--n", "1"], "--altitude-gap"),
        (["experiment", "campaign", "--duration", "inf"], "--duration"),
        (["run", "single-swarm", "--duration", "nan"], "--duration"),
        (["domain", "--dt", "1e308"], "--dt"),
        (["domain", "--dt", "inf"], "--dt"),
        (["domain", "--dt", "3.0", "--horizon", "2.0"], "--dt"),
        (["domain", "--horizon", "inf"], "--horizon"),
        (["domain", "--speed-a", "1e308"], "--speed-a"),
        (["domain", "--speed-b", "2e4"], "--speed-b"),
        (["domain", "--turn-a", "1e300"], "--turn-a"),
        (["domain", "--radius", "1e-300"], "--radius"),
        (["domain", "--radius", "1e308"], "--radius"),
        (["domain", "--headings", "0,inf"], "--headings"),
        (["stability", "--sweep", "cohesion=0:1e308:3"], "--sweep"),
        (["stability", "--sweep", "speed=1:1e9:3"], "--sweep"),
    ],
)
def test_non_finite_and_out_of_bounds_options_are_one_line_naming_the_option(
    tmp_path, capsys, argv, named
):
    # each option's own bounds come first: the message names it (not a derived size's option)
    out = tmp_path / "out"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an overflow warning is a failure too
        assert _status([*argv, "--out", str(out)]) == 2
    line = _one_line(capsys)
    assert named in line and "Traceback" not in line
    assert list(tmp_path.iterdir()) == []


def test_domain_with_a_huge_radius_is_refused_at_once(tmp_path):
    # it ran forever on a NaN grid; now it is refused before solving
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-m", "swarmguard", "domain", "--out", str(tmp_path / "d"),
         "--radius", "1e308"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert done.returncode == 2 and "--radius" in done.stderr
    assert done.stderr.count("\n") == 1
    assert list(tmp_path.iterdir()) == []
