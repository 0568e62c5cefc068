"""Decision-cycle time against N: rule mechanisms vs the MPC baselines (seed §5.3, Fig. 7).

Run from the repository root::

    .venv/bin/python benchmarks/runtime.py                          # the defaults, a few minutes
    .venv/bin/python benchmarks/runtime.py --sizes 2,6,10 --rule-sizes 1000 --json results/rt.json

The measurement is ``swarmguard experiment runtime`` (``swarmguard.experiments.runtime``): one
swarm of N UAVs crossed at 90° by a non-cooperative intruder, flown under the overall and member
mechanisms (one decision cycle = one simulator step) and under the central and distributed MPC
(one decision cycle = one re-plan of the whole swarm, every 0.5 s), all in this one process. Every
cycle of each flight is timed. The script prints a Markdown report (machine, table, fitted growth
exponents, the speed ratio at N = 10) and PASS/FAIL/SKIP checks. Exit status: 0 when no check
fails (a check whose N was not measured is skipped), 1 when a target fails (one ``TARGET FAILED:
...`` line per failed check on stderr; ``TARGET NOT MEASURED: ...`` for a skipped one, see
targets.py), 2 on bad options.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import subprocess
import sys
import time

from targets import exit_status  # benchmarks/ is the script's folder

# checks
T_RATIO_N, T_RATIO = 10, 1000.0  # rules at least 1,000x faster than mpc-central at N = 10
T_SEED_MS, T_SEED_N = 25.0, 10  # the seed: the rule method under 25 ms for N <= 10


def _sizes(text: str) -> list[int]:
    return [int(float(v.replace("_", ""))) for v in text.split(",") if v.strip()]


def _git_revision() -> str:
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=here, capture_output=True, text=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=here, capture_output=True, text=True,
        ).stdout.strip()  # fmt: skip
        return rev + ("+dirty" if dirty else "") if rev else "unknown"
    except OSError:
        return "unknown"


def checks(rows: list[dict]) -> list[str]:
    """PASS/FAIL/SKIP lines for the targets."""
    med = {(r["controller"], r["n"]): r["median_ms"] for r in rows}
    step = {(r["controller"], r["n"]): r["step_median_ms"] for r in rows}
    out = []
    central = med.get(("mpc-central", T_RATIO_N))
    for c in ("overall", "member"):
        mine = med.get((c, T_RATIO_N))
        if central is None or mine is None:
            out.append(f"- SKIP: {c} vs mpc-central at N={T_RATIO_N} (not measured)")
            continue
        ratio = central / mine
        verdict = "PASS" if ratio >= T_RATIO else "FAIL"
        whole = step[(c, T_RATIO_N)]
        out.append(
            f"- {verdict}: {c} >= {T_RATIO:,.0f}x faster than mpc-central at N={T_RATIO_N} "
            f"(decision against decision): {central:.1f} / {mine:.4f} ms = {ratio:,.0f}x; "
            f"against the rules' whole step ({whole:.4f} ms): {central / whole:,.0f}x"
        )
    for c in ("overall", "member"):
        worst = [v for (k, n), v in med.items() if k == c and n <= T_SEED_N]
        if worst:
            verdict = "PASS" if max(worst) < T_SEED_MS else "FAIL"
            out.append(
                f"- {verdict}: {c} under {T_SEED_MS:g} ms per cycle for N <= {T_SEED_N} (seed "
                f"§5.3): worst median {max(worst):.4f} ms"
            )
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default="2,4,6,8,10,12,14,16,18,20")
    p.add_argument("--rule-sizes", default="100,1000,10000")
    p.add_argument("--max-n-mpc", type=int, default=20)
    p.add_argument("--duration", type=float, default=24.0, help="seconds flown per measurement")
    p.add_argument("--repeats", type=int, default=1, help="flights (seeds) per controller and N")
    p.add_argument("--json", help="also write machine, options, rows and checks to this path")
    args = p.parse_args(argv)

    from swarmguard.experiments import runtime as rt
    from swarmguard.io import markdown_table

    load0 = list(os.getloadavg())
    t0 = time.perf_counter()

    def progress(done: int, total: int, label: str) -> None:
        print(f"[{done}/{total}] {label} ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)

    ms = rt.run_all(
        _sizes(args.sizes), _sizes(args.rule_sizes), rt.CONTROLLERS, args.max_n_mpc,
        args.duration, 0, args.repeats, progress=progress,
    )  # fmt: skip
    rows, extra = rt.results(ms, vars(args))
    check_lines = checks(rows)
    mach = extra["machine"]
    load1 = list(os.getloadavg())
    lines = [
        f"- date: {_dt.datetime.now(_dt.UTC).isoformat(timespec='seconds')}; swarmguard checkout "
        f"{_git_revision()}",
        f"- machine: {mach['cpu']}; {mach['platform']}; CPUs: {mach['cpus']}",
        f"- python {mach['python']}, numpy {mach['numpy']}, numba {mach['numba']} "
        f"({mach['numba_threads']} threads), casadi {mach['casadi']} (IPOPT, MUMPS)",
        f"- load average (1/5/15 min) at start: {load0}, at end: {load1}",
        f"- wall time of the whole benchmark: {time.perf_counter() - t0:.0f} s",
        "",
        markdown_table(rows, digits=3),
        markdown_table(extra["exponents"], digits=2),
        *check_lines,
    ]
    print("\n".join(lines))
    if args.json:
        payload = {"rows": rows, **extra, "checks": check_lines, "load": [load0, load1]}
        from swarmguard.io import dumps_json

        with open(args.json, "w") as f:
            f.write(dumps_json(payload) + "\n")
    return exit_status(check_lines)


if __name__ == "__main__":
    sys.exit(main())
