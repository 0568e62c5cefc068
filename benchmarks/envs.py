"""Environment steps per second against the simulator's own step, for 10, 100 and 1,000 agents.

Run from the repository root::

    .venv/bin/python benchmarks/envs.py                       # N = 10, 100, 1,000
    .venv/bin/python benchmarks/envs.py --sizes 10,1000 --rounds 30 \
        --json results/envs.json

For each N the built-in ``crossing`` scenario is scaled to two swarms of N/2 UAVs (start spread
grown with sqrt(N), so the density stays that of the built-in), and every UAV is an agent of
``SwarmParallelEnv``. Three loops are timed in the same process, interleaved in rounds of
``--block`` steps so that a change of machine load hits all of them alike:

- ``simulator``: ``swarmguard.step(state, params)`` of the very world state the env steps next
  (the reference: the rules flying every UAV, on the same geometry);
- ``env``: ``env.step(actions)``, PettingZoo's dict API, random actions drawn beforehand;
- ``world``: ``env.world.step(actions)``, the batched core the env wraps (arrays in, arrays out);
- ``env, rules computed``: ``env.step(actions)`` with ``simulate.SKIP_OVERRIDDEN_RULES`` off.
  Every UAV is an agent here, so the env's step does not compute the rules' command, which the
  learners' rates replace everywhere (``simulate.step``'s ``replaces_rules``); this loop computes
  it and throws it away, as the simulator's step does: the like-for-like reading of what the
  dict API and the world's own work cost, beside the target's (the env as it runs against the
  simulator's full step).

The episode is reset whenever it ends (or every agent is gone). The report gives the median
step time of each loop, steps per second, and the env's overhead over the simulator's step two
ways: the median env step against the median simulator step (pooled over both loops), and,
*paired*, the median over steps of each env step against the simulator step timed right before
it on the same state. The target, an overhead under 30 % at N = 1,000, is checked on the paired
one: on this shared machine the load changes between the env's and the world's blocks, which
moves the pooled ratio (+25 % to +74 % in three runs a minute apart) but hits both terms of a
pair alike. Exit status as in benchmarks/README.md (targets.py).

The pairs are also timed in the thread's CPU time (``time.thread_time``: the ``paired CPU``
columns; reported while the step's kernels run their serial builds, all the sizes here, since a
worker thread's time is not the calling thread's). A process descheduled in the middle of a step
waits without using CPU: on a machine shared by other processes that wait pads both terms of a
wall-clock pair and pulls their ratio toward 1, which the CPU time does not see (it still sees
the cache misses the other processes cause). The check stays on the wall-clock pairs; the CPU
time is the steadier reading of the same overhead.

``--profile N`` instead runs ``env.step`` 300 times at N agents under cProfile and prints the
functions by own time, and the median CPU time of each part of ``env.step`` measured as the
benchmark runs it (a simulator step and a fresh actions dict before each env step)::

    .venv/bin/python benchmarks/envs.py --profile 1000
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import numpy as np

from step import _git_revision, _loadavg  # benchmarks/ is the script's folder
from targets import check_line, exit_status

DEFAULT_SIZES = (10, 100, 1_000)
T_N, T_OVERHEAD = 1_000, 0.30


def _world(n: int):
    import swarmguard as sg
    from swarmguard.envs import SwarmParallelEnv

    half = max(1, n // 2)
    spread = 250.0 * (half / 8) ** 0.5
    overrides = {"swarms[*].count": half, "swarms[*].spread": spread}
    sc = sg.load_scenario("crossing", overrides)
    return sc, SwarmParallelEnv(sc, max_steps=10_000)


LOOPS = ("env", "world", "env_rules")


def measure(n: int, rounds: int, block: int, seed: int = 0) -> dict:
    import importlib

    import swarmguard as sg

    simulate = importlib.import_module("swarmguard.simulate")  # the module, not the function

    sc, env = _world(n)
    rng = np.random.default_rng(seed)
    state, params = sg.build(sc)
    env.reset(seed=sc.simulation.seed)

    def actions_dict():
        return {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}

    for _ in range(5):  # warm-up: kernels loaded or compiled
        state = sg.step(state, params)
        env.step(actions_dict())
        env.world.step(rng.uniform(-1, 1, (env.world.rows.size, 2)))
    times: dict[str, list[float]] = {"simulator": [], **{k: [] for k in LOOPS}}
    # the simulator step timed right before each loop's step: its pair
    ref: dict[str, list[float]] = {k: [] for k in LOOPS}
    # the same pairs in the thread's CPU time (module docstring)
    cpu: dict[str, list[float]] = {k: [] for k in LOOPS}
    cpu_ref: dict[str, list[float]] = {k: [] for k in LOOPS}
    wall, tt = time.perf_counter, time.thread_time
    for _ in range(rounds):
        for loop in LOOPS:
            simulate.SKIP_OVERRIDDEN_RULES = loop != "env_rules"
            for _ in range(block):
                if not env.agents:
                    env.reset(seed=sc.simulation.seed)
                w = env.world
                # the reference: the simulator's own step of the very state the env steps next
                c0, t0 = tt(), wall()
                sg.step(w.state, w.params)
                t1, c1 = wall(), tt()
                times["simulator"].append(t1 - t0)
                ref[loop].append(t1 - t0)
                cpu_ref[loop].append(c1 - c0)
                if loop != "world":
                    acts = actions_dict()
                    c0, t0 = tt(), wall()
                    env.step(acts)
                else:
                    acts = rng.uniform(-1, 1, (w.rows.size, 2))
                    c0, t0 = tt(), wall()
                    w.step(acts)
                t1, c1 = wall(), tt()
                times[loop].append(t1 - t0)
                cpu[loop].append(c1 - c0)
            env.reset(seed=sc.simulation.seed)  # the world loop leaves env.agents stale
    simulate.SKIP_OVERRIDDEN_RULES = True
    med = {k: float(np.median(v)) for k, v in times.items()}
    # the thread's CPU time holds only while every kernel runs its serial build (no worker thread)
    serial = _serial(n, sc)
    return {
        "n": n,
        "agents": len(env.possible_agents),
        "steps_per_loop": len(times["env"]),
        "median_ms": {k: v * 1e3 for k, v in med.items()},
        "steps_per_s": {k: 1.0 / v for k, v in med.items()},
        "overhead_env": med["env"] / med["simulator"] - 1.0,
        "overhead_world": med["world"] / med["simulator"] - 1.0,
        "overhead_env_rules": med["env_rules"] / med["simulator"] - 1.0,
        # median over steps of (step / its paired simulator step): a load that changes between
        # the env's and the world's blocks moves both terms of a pair alike
        "paired_env": _paired(times["env"], ref["env"]),
        "paired_world": _paired(times["world"], ref["world"]),
        "paired_env_rules": _paired(times["env_rules"], ref["env_rules"]),
        "paired_env_cpu": _paired(cpu["env"], cpu_ref["env"]) if serial else float("nan"),
        "paired_world_cpu": _paired(cpu["world"], cpu_ref["world"]) if serial else float("nan"),
        "paired_env_rules_cpu": (
            _paired(cpu["env_rules"], cpu_ref["env_rules"]) if serial else float("nan")
        ),
        "median_cpu_ms": {
            k: float(np.median(v)) * 1e3
            for k, v in (("simulator", np.concatenate(list(cpu_ref.values()))), *cpu.items())
        },
    }


def _paired(steps, refs) -> float:
    """The median over steps of each step's time over its pair's, minus 1 (pairs whose reference
    took no measurable time, a coarse CPU clock, are left out)."""
    steps, refs = np.asarray(steps), np.asarray(refs)
    ok = refs > 0
    return float(np.median(steps[ok] / refs[ok])) - 1.0


def _serial(n: int, sc) -> bool:
    """Whether the step's kernels run their serial builds at ``n`` UAVs (``_jit.kernel``)."""
    from swarmguard import threads

    work = n * (sc.simulation.max_neighbors + 4)
    return not threads.STATE.parallel or threads.STATE.threads <= 1 or work < threads.STATE.min_work


def profile(n: int, steps: int = 300, seed: int = 0) -> None:
    """cProfile of ``env.step`` at ``n`` agents, then the dict API's parts (module doc)."""
    import cProfile
    import pstats

    import swarmguard as sg

    sc, env = _world(n)
    rng = np.random.default_rng(seed)
    env.reset(seed=sc.simulation.seed)

    def actions():
        return {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}

    for _ in range(5):
        env.step(actions())
    drawn = [actions() for _ in range(20)]
    prof = cProfile.Profile()
    for k in range(steps):
        if not env.agents:
            env.reset(seed=sc.simulation.seed)
        acts = drawn[k % 20]
        if len(acts) != len(env.agents):
            acts = {a: acts[a] for a in env.agents}
        prof.enable()
        env.step(acts)
        prof.disable()
    pstats.Stats(prof).sort_stats("tottime").print_stats(15)
    # the parts, as SwarmParallelEnv.step runs them, each timed on its own
    pc = time.thread_time  # CPU time: steadier than the wall clock beside other processes
    parts: dict[str, list[float]] = {}
    for _ in range(steps):
        if not env.agents:
            env.reset(seed=sc.simulation.seed)
        w = env.world
        t0 = pc()
        sg.step(w.state, w.params)
        sim = pc() - t0
        acts, names = actions(), env.agents
        marks = [pc()]
        flat = env._actions(acts).reshape(-1, 2)
        marks.append(pc())
        result = w.step(flat)
        marks.append(pc())
        if w.agents.size != len(names):
            env.agents = [env.possible_agents[a] for a in w.agents.tolist()]
        if env._names is not names or len(env._all_false) != len(names):
            env._names, env._all_false = names, dict.fromkeys(names, False)
        marks.append(pc())
        out = [env._keyed(names, result.obs)]
        marks.append(pc())
        out.append(env._keyed(names, result.reward.tolist()))
        marks.append(pc())
        out += [env._flags(names, result.terminated), env._flags(names, result.truncated)]
        marks.append(pc())
        out.append(env._infos(names, result))
        marks.append(pc())
        del out  # freeing the step's five dicts
        marks.append(pc())
        names_ = ("actions", "world.step", "agents", "observations", "rewards", "flags", "infos",
                  "free")  # fmt: skip
        for key, a, b in zip(names_, marks[:-1], marks[1:], strict=True):
            parts.setdefault(key, []).append(b - a)
        parts.setdefault("simulator step", []).append(sim)
    print(f"N = {n}: median CPU ms per step")
    for key, v in parts.items():
        print(f"  {key:16s} {np.median(v) * 1e3:8.3f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=",".join(map(str, DEFAULT_SIZES)))
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--block", type=int, default=20)
    ap.add_argument("--json", default=None)
    ap.add_argument("--profile", type=int, default=None, metavar="N",
                    help="profile env.step at N agents instead (no target checked)")  # fmt: skip
    args = ap.parse_args(argv)
    if args.profile is not None:
        if args.profile < 2:
            ap.error("--profile: expected N >= 2")
        profile(args.profile)
        return 0
    try:
        sizes = [int(s) for s in args.sizes.split(",")]
    except ValueError:
        ap.error(f"--sizes: expected comma-separated integers, got {args.sizes!r}")
    if any(n < 2 for n in sizes) or args.rounds < 1 or args.block < 1:
        ap.error("--sizes: expected N >= 2; --rounds and --block >= 1")
    load0 = _loadavg()
    rows = [measure(n, args.rounds, args.block) for n in sizes]
    cpu = os.cpu_count()
    print(f"machine: {platform.machine()}, {cpu} cores, Python {platform.python_version()}; "
          f"swarmguard checkout {_git_revision()}")  # fmt: skip
    print(f"load average (1/5/15 min) at start: {load0}, at end: {_loadavg()}")
    print("\n| N | simulator step (ms) | env.step (ms) | world.step (ms) | env steps/s | "
          "env overhead | world overhead | env overhead, paired | world overhead, paired | "
          "env overhead, paired CPU | world overhead, paired CPU | "
          "env, rules computed: overhead, paired | same, paired CPU |")  # fmt: skip
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        m = r["median_ms"]
        print(
            f"| {r['n']:,} | {m['simulator']:.3f} | {m['env']:.3f} | {m['world']:.3f} | "
            f"{r['steps_per_s']['env']:,.0f} | {r['overhead_env']:+.0%} | "
            f"{r['overhead_world']:+.0%} | {r['paired_env']:+.0%} | {r['paired_world']:+.0%} | "
            f"{r['paired_env_cpu']:+.0%} | {r['paired_world_cpu']:+.0%} | "
            f"{r['paired_env_rules']:+.0%} | {r['paired_env_rules_cpu']:+.0%} |"
        )
    target = next((r for r in rows if r["n"] == T_N), None)
    ok = None if target is None else target["paired_env"] < T_OVERHEAD
    got = (
        "not measured" if target is None
        else f"{target['paired_env']:+.1%} paired ({target['overhead_env']:+.1%} of the medians, "
        f"{target['paired_env_cpu']:+.1%} paired in CPU time; with the rules computed "
        f"{target['paired_env_rules']:+.1%} paired, {target['paired_env_rules_cpu']:+.1%} in CPU "
        "time)"
    )  # fmt: skip
    checks = [check_line(f"env.step adds under {T_OVERHEAD:.0%} at N = {T_N:,}: {got}", ok)]
    print()
    print("\n".join(checks))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "checks": checks}, f, indent=2)
    return exit_status(checks)


if __name__ == "__main__":
    sys.exit(main())
