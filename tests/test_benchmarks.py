"""The benchmarks' exit status (benchmarks/targets.py): 1 on a failed target, 0 otherwise, and a
target whose size was not measured is reported, never passed silently."""

from __future__ import annotations

import io
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
sys.path.insert(0, str(BENCHMARKS))

targets = pytest.importorskip("targets")


def _status(lines: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    return targets.exit_status(lines, file=err), err.getvalue()


def test_a_failed_target_exits_1_and_says_which():
    lines = [targets.check_line("N=10 under 0.1 ms: 0.2 ms", False),
             targets.check_line("N=100 under 1 ms: 0.5 ms", True)]  # fmt: skip
    assert lines[0] == "- FAIL: N=10 under 0.1 ms: 0.2 ms"
    status, err = _status(lines)
    assert status == 1
    assert err.splitlines() == ["TARGET FAILED: N=10 under 0.1 ms: 0.2 ms"]


def test_passing_targets_exit_0_quietly():
    assert _status([targets.check_line("a", True), targets.check_line("b", True)]) == (0, "")
    assert _status([]) == (0, "")


def test_a_target_not_measured_is_visible_but_does_not_fail():
    lines = [targets.check_line("N=100,000 under 1 GB: N=100000 not measured", None),
             targets.check_line("N=10 under 0.1 ms", True)]  # fmt: skip
    status, err = _status(lines)
    assert status == 0
    assert err.splitlines() == ["TARGET NOT MEASURED: N=100,000 under 1 GB: N=100000 not measured"]
    status, err = _status([*lines, targets.check_line("x", False)])
    assert status == 1 and "TARGET NOT MEASURED" in err and "TARGET FAILED: x" in err


def test_every_benchmark_with_a_target_uses_the_shared_helper():
    for name in ("step", "hji", "runtime", "safety_step", "size_study"):
        text = (BENCHMARKS / f"{name}.py").read_text()
        assert "from targets import" in text and "exit_status(" in text, name
        assert "def exit_status" not in text, name


def test_hji_reports_its_unmeasured_targets():
    hji = pytest.importorskip("hji")
    rows = [{"n": 51, "preset": "high", "fused": True, "wall_s": 9.0, "peak_mb": None,
             "max_rss_mb": 100.0}]  # fmt: skip
    lines = [targets.check_line(line, ok) for line, ok in hji.checks(rows)]
    status, err = _status(lines)
    assert status == 1  # 51^3 took 9 s > 5 s
    assert "TARGET FAILED: 51^3 high fused under 5 s" in err
    assert err.count("TARGET NOT MEASURED: 101^3 high") == 2  # its time and its memory


def test_runtime_benchmark_skips_are_reported():
    runtime = pytest.importorskip("runtime")
    lines = runtime.checks([])
    assert lines and all(line.startswith("- SKIP: ") for line in lines)
    status, err = _status(lines)
    assert status == 0 and err.count("TARGET NOT MEASURED") == len(lines)


def test_a_benchmark_script_exits_1_on_a_failed_target(tmp_path):
    # through a real process, as CI runs it: the helper's status is the script's
    script = tmp_path / "bench.py"
    script.write_text(
        "import sys\n"
        f"sys.path.insert(0, {str(BENCHMARKS)!r})\n"
        "from targets import check_line, exit_status\n"
        "sys.exit(exit_status([check_line('t', sys.argv[1] == 'pass')]))\n"
    )
    for arg, code in (("pass", 0), ("fail", 1)):
        done = subprocess.run([sys.executable, str(script), arg], capture_output=True, text=True)
        assert done.returncode == code, done.stderr
