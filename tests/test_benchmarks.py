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
    for name in ("step", "hji", "runtime", "safety_step", "size_study", "threads", "orca"):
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


def test_threads_benchmark_checks_busy_and_idle():
    bench = pytest.importorskip(
        "threads"
    )  # benchmarks/threads.py (the package's is swarmguard.threads)
    row = lambda n, one, two: {"n": n, "one_ms": one, "two_ms": two, "speedup": one / two}  # noqa: E731
    res = {
        "blocks": {
            "busy": {"rows": [row(1000, 1.0, 1.05), row(10_000, 10.0, 12.0)]},
            "idle": {"rows": [row(10_000, 10.0, 9.0), row(100_000, 100.0, 55.0)]},
        }
    }
    lines = bench.checks(res)
    status, err = _status(lines)
    assert status == 1
    assert err.count("TARGET FAILED") == 1 and "busy, N=10,000" in err  # +20 % > +10 %
    assert [line.split(":")[0] for line in lines] == ["- PASS", "- FAIL", "- PASS"]  # idle 1.82x
    res["blocks"]["idle"]["rows"] = [row(100_000, 100.0, 70.0)]  # 1.43x < 1.6x
    assert "idle, N=100,000" in _status(bench.checks(res))[1]


def test_threads_idle_check_uses_the_rounds_on_two_cores():
    bench = pytest.importorskip("threads")
    assert bench.host_bound([40.0, 40.0]) == 2.0
    assert bench.host_bound([25.0, 45.0]) == pytest.approx(1 + 25 / 45)  # 1.56x at best
    two = {"cpu_ms": [40.0, 41.0], "pair": [1.02, 0.95]}
    assert bench.clean([two, {"cpu_ms": [39.0, 44.0], "pair": [1.0, 1.1]}])
    assert not bench.clean([two, {"cpu_ms": [40.0, 22.0], "pair": [1.0, 1.0]}])  # one CPU fast
    assert not bench.clean([two, {"cpu_ms": [40.0, 41.0], "pair": [1.3, 1.0]}])  # one core's ALUs
    assert not bench.clean([{"cpu_ms": [40.0, 41.0], "pair": [1.0, 1.8]}])  # one core's reads

    def rnd(probes, one, two):
        return {"probes": probes, "one_ms": one, "two_ms": two, "clean": bench.clean(probes),
                "bound": bench.host_bound(probes[0]["cpu_ms"])}  # fmt: skip

    off = [{"cpu_ms": [40.0, 22.0], "pair": [1.0, 1.0]}] * 2
    # 8 rounds on two cores (2.0x), 12 with one CPU fast (1.4x): the check is made on the first
    rounds = [rnd([two, two], 200.0, 100.0)] * 8 + [rnd(off, 150.0, 107.0)] * 12
    row = {"n": 100_000, **bench.summarize_rounds(rounds)}
    assert row["clean_rounds"] == 8 and row["clean_speedup"] == pytest.approx(2.0)
    assert row["speedup"] < 1.6  # all rounds: 150 / 107 ms
    res = {"blocks": {"busy": {"rows": []}, "idle": {"rows": [row]}}}
    (line,) = bench.checks(res)
    assert line.startswith("- PASS") and "8 of 20 rounds" in line and "all 20 rounds" in line
    # the clean rounds decide: slow there too and it fails
    rounds = [rnd([two, two], 200.0, 140.0)] * 8 + [rnd(off, 150.0, 75.0)] * 12
    res["blocks"]["idle"]["rows"] = [{"n": 100_000, **bench.summarize_rounds(rounds)}]
    status, err = _status(bench.checks(res))
    assert status == 1 and "1.43x" in err
    # too few clean rounds: not measured, shown, not passed
    rounds = [rnd([two, two], 200.0, 100.0)] * (bench.MIN_CLEAN - 1) + [rnd(off, 150, 107)] * 20
    res["blocks"]["idle"]["rows"] = [{"n": 100_000, **bench.summarize_rounds(rounds)}]
    status, err = _status(bench.checks(res))
    assert status == 0 and "TARGET NOT MEASURED" in err and f"only {bench.MIN_CLEAN - 1}" in err


def test_orca_benchmark_checks_every_size_and_the_2x_from_10000():
    orca = pytest.importorskip("orca")
    row = lambda n, ratio: {"n": n, "ratio": ratio, "orca_ms": ratio, "swarmguard_ms": 1.0}  # noqa: E731
    rows = [row(10, 1.2), row(100, 0.9), row(10_000, 1.8), row(100_000, 2.5)]
    lines = orca.checks(rows)
    status, err = _status(lines)
    assert status == 1
    assert [line.split(":")[0] for line in lines] == [
        "- PASS", "- FAIL", "- PASS", "- FAIL", "- PASS", "- PASS",
    ]  # fmt: skip
    assert "N=100: swarmguard step faster" in err and "N=10,000: swarmguard step >= 2x" in err
    status, err = _status(orca.checks([row(1_000, 3.0)]))  # 10 and 100,000 left out
    assert status == 0 and err.count("TARGET NOT MEASURED") == 2


def test_step_benchmark_checks_the_million():
    step = pytest.importorskip("step")
    rec = lambda n, ms, rss: {"n": n, "compiled": {"median_ms": ms}, "max_rss_mib": rss}  # noqa: E731
    lines = [x for x in step._lines(step.checks({100_000: rec(100_000, 100.0, 300.0) | {
        "reference": None, "speedup": None, "tracemalloc_peak_mib": 50.0},
        1_000_000: rec(1_000_000, 1200.0, 1500.0)}))]  # fmt: skip
    million = [x for x in lines if "1,000,000" in x]
    assert million == [
        "- FAIL: N=1,000,000 within 11x the time of N=100,000: 1200 / 100.0 ms = 12.00x",
        "- PASS: N=1,000,000 compiled max RSS < 2 GB: process max RSS 1500 MB",
    ]
    assert any(x.startswith("- SKIP: N=100,000 compiled >= 5x") for x in lines)  # no reference


def test_step_benchmark_checks_issue_15s_speedup_over_the_reference():
    step = pytest.importorskip("step")
    rec = lambda ref: {  # noqa: E731
        "n": 100_000, "compiled": {"median_ms": 100.0}, "max_rss_mib": 300.0,
        "reference": {"median_ms": ref}, "speedup": ref / 100.0, "tracemalloc_peak_mib": 50.0,
    }  # fmt: skip
    for ref, verdict in ((400.0, "FAIL"), (520.0, "PASS")):  # 4x fails, 5.2x passes
        row = [x for x in step._lines(step.checks({100_000: rec(ref)})) if "reference" in x]
        assert row == [f"- {verdict}: N=100,000 compiled >= 5x faster than reference: "
                       f"{ref:.1f} / 100.0 ms = {ref / 100:.2f}x"]  # fmt: skip


def test_step_benchmark_checks_the_paired_growth_ratio_when_there_is_one():
    step = pytest.importorskip("step")
    rec = lambda n, ms: {  # noqa: E731
        "n": n, "compiled": {"median_ms": ms}, "max_rss_mib": 900.0, "reference": None,
        "speedup": None, "tracemalloc_peak_mib": 50.0,
    }  # fmt: skip
    by_n = {100_000: rec(100_000, 100.0), 1_000_000: rec(1_000_000, 1200.0)}
    paired = {"ratio_median": 10.4, "ratio_q25": 10.1, "ratio_q75": 10.9, "pairs": 15}
    row = [x for x in step._lines(step.checks(by_n, paired)) if "within 11x" in x]
    assert row == [
        "- PASS: N=1,000,000 within 11x the time of N=100,000: paired median 10.40x "
        "(IQR 10.10-10.90) over 15 rounds; timed apart 1200 / 100.0 ms = 12.00x"
    ]
    paired["ratio_median"] = 11.2  # the paired ratio decides, whatever the per-N medians say
    by_n[1_000_000]["compiled"]["median_ms"] = 900.0
    row = [x for x in step._lines(step.checks(by_n, paired)) if "within 11x" in x]
    assert row[0].startswith("- FAIL: N=1,000,000 within 11x")


def test_step_benchmark_pairs_its_growth_rounds():
    step = pytest.importorskip("step")
    rec = step.growth_worker(100, 400, pairs=3, warmup=1)
    assert len(rec["rounds"]) == 3 and rec["small_n"] == 100 and rec["big_n"] == 400
    ratios = sorted(r["big_ms"] / r["small_ms"] for r in rec["rounds"])
    assert rec["ratio_median"] == pytest.approx(ratios[1])
    assert all(r["small_ms"] > 0 and r["big_ms"] > 0 for r in rec["rounds"])


def test_hji_checks_against_hj_reachability():
    hji = pytest.importorskip("hji")
    rows = [{"n": 51, "preset": "high", "fused": True, "wall_s": 2.0}]
    assert all(ok is None for _, ok in hji.hj_checks(rows, []))  # not installed: not measured
    theirs = [{"n": 51, "wall_s": 5.0, "sign_agreement": 0.9995}]
    (speed, ok_speed), (sign, ok_sign) = hji.hj_checks(rows, theirs)
    assert not ok_speed and "5.00 / 2.00 s = 2.50x" in speed  # 2.5x < 3x
    assert ok_sign and "99.9500%" in sign
    # solved in turn with theirs: the ratio is against those solves, not the row's
    theirs[0]["ours_wall_s"] = 1.6
    (speed, ok_speed), _ = hji.hj_checks(rows, theirs)
    assert ok_speed and "5.00 / 1.60 s = 3.12x" in speed
